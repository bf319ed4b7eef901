"""``gmti-bias bench --docs-page`` (core.commands.bench_page): the page holds the bench's printed
lines as they were printed, under a header naming the command, processor and load; the command
line wires the flag to the figures it asked for. Expected values are the lines the test prints."""
from core.commands import bench, bench_page, cli


def test_page_is_the_printed_lines_with_sub_bullets_and_markup_escaped():
    text = "figure a: 1.0 s (goal < 2 s)\n  part of a: x0.5 | *not bold*\n\nfigure_b `code` [x]\n"
    page = bench_page.bench_markdown(text, "gmti-bias bench --docs-page p.md", "CPU X, 2 cores", "0.1/0.2/0.3",
                                     "0.4/0.5/0.6")
    lines = page.splitlines()
    assert lines[0].startswith("*Written by `gmti-bias bench --docs-page p.md` on CPU X, 2 cores; load average")
    assert "0.1/0.2/0.3 before, 0.4/0.5/0.6 after" in lines[0]
    assert lines[2:] == ["- figure a: 1.0 s (goal \\< 2 s)", "    - part of a: x0.5 \\| \\*not bold\\*",
                         "- figure\\_b \\`code\\` \\[x\\]"]


def test_run_with_page_writes_what_fn_printed_and_returns_its_result(tmp_path, capsys):
    page = tmp_path / "bench.md"

    def fn():
        print("one figure: 2.0 s")
        return {"figure_s": 2.0}

    assert bench_page.run_with_page(fn, page, "cmd") == {"figure_s": 2.0}
    assert page.read_text().splitlines()[2:] == ["- one figure: 2.0 s"]
    assert "one figure: 2.0 s" in capsys.readouterr().out  # still printed


def test_bench_flag_writes_the_page_of_the_figures_asked_for(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "budget_bench", lambda: print("budget line"))
    page = tmp_path / "b.md"
    assert cli.main(["bench", "--budget", "--docs-page", str(page)]) == 0
    text = page.read_text()
    assert f"`gmti-bias bench --budget --docs-page {page}`" in text and "- budget line" in text
