"""The Scenario folder (file, upload, recorded-data upload, settings download, seed, runs) and the
Presets folder."""
from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from core import api

from ..text import MAX_NAME_CHARS, describe, md_text, one_line, size_text
from ..uploads import MAX_RECORDING_BYTES, MAX_UPLOAD_BYTES, RECORDING_FILE, UploadGuard, too_big
from ..view import Recording
from . import Quiet
from .status import StatusPanel

PRESETS = {
    # the paper's Figure 4 cases: the curves to compute and the fiducial source of the estimator
    "No bias vs inflated noise": (("no_bias", "bias_comp"), ()),
    "Surveyed static movers": (("no_bias", "bias_comp"), ("surveyed",)),
    "Non-surveyed static movers": (("no_bias", "bias_comp"), ("non_surveyed",)),
    "Moving targets only": (("no_bias", "bias_comp"), ("tracks",)),
    "All five Fig. 4 curves": (api.PAPER_MODES, ("surveyed",)),
}
UPLOADED = "uploaded: "
"""An uploaded scenario's name in the dropdown: this, then its file's name."""


class ScenarioPanel:
    """Which scenario the controls edit: a file of scenarios/ (or the one given at start) or an
    upload; the seed and Monte-Carlo runs; the paper's presets.

    A scenario chosen or uploaded is validated here, then handed to ``on_scenario(scn, name)``;
    a refused one is shown in the status panel and changes nothing. The dropdown's table
    (name -> file, or None for an upload, kept as parsed) is written by upload callbacks and
    read by the dropdown's: guarded by the dashboard's lock. Parsing runs outside that lock, one
    upload at a time (``_one_parse``, a limit and not a guard of state: each upload may build a
    world as large as the budget allows, and a page waits for nothing else meanwhile).

    A STANAG 4607 upload (``load_recording``) is only size-checked here and handed, undecoded,
    to ``on_recording(Recording)``: the worker decodes it (app.view.Recording).
    """

    def __init__(self, gui, server, lock: threading.RLock, quiet: Quiet, status: StatusPanel, scenario_path: Path,
                 runs: int, seed: int, *, on_scenario: Callable, on_preset: Callable, settings: Callable,
                 on_recording: Callable | None = None):
        self._lock, self._quiet, self._status = lock, quiet, status
        self._on_scenario, self._settings = on_scenario, settings
        self._on_recording = on_recording
        self._files: dict[str, Path | None] = {p.name: p for p in api.list_scenarios()}
        self._uploaded: dict[str, object] = {}  # "uploaded: name" -> its scenario
        self._one_parse = threading.BoundedSemaphore(1)
        known = self._files.get(scenario_path.name)
        if known is None or known.resolve() != scenario_path.resolve():
            self._files[scenario_path.name] = scenario_path
        with gui.add_folder("Scenario", expand_by_default=False):
            self.dropdown = gui.add_dropdown("scenario", tuple(self._files), initial_value=scenario_path.name)
            self.dropdown.on_update(lambda e: self.load_named(self.dropdown.value))
            self.upload = gui.add_upload_button(
                "Upload scenario TOML", mime_type=".toml,text/plain,application/toml",
                hint=f"at most {size_text(MAX_UPLOAD_BYTES)}")
            self.upload.on_upload(self._on_upload)
            self.upload_4607 = gui.add_upload_button(
                "Upload recorded STANAG 4607", mime_type=".4607,application/octet-stream",
                hint=f"a recorded GMTI mission (.4607), at most {size_text(MAX_RECORDING_BYTES)}; estimated in the "
                     "scenario chosen here (its terrain must cover the reports)")
            self.upload_4607.on_upload(self._on_upload_4607)
            self.recording_note = gui.add_markdown("", visible=False)
            gui.add_button("Download settings (TOML)").on_click(self.download_toml)
            self.seed = gui.add_number("seed", int(seed), min=0, max=2**31 - 1, step=1)
            self.runs = gui.add_slider("Monte-Carlo runs", 1, 100, 1, int(runs))
        with gui.add_folder("Presets (paper Fig. 4)"):
            for name, (curves, sources) in PRESETS.items():
                gui.add_button(name).on_click(lambda e, c=curves, s=sources: on_preset(c, s))
        self._guard = UploadGuard(server, self.upload, status.show_error)
        self._guard_4607 = UploadGuard(server, self.upload_4607, status.show_error, MAX_RECORDING_BYTES,
                                       RECORDING_FILE)

    def load_named(self, name):
        """The dropdown's choice: load its file (or take the upload kept under that name)."""
        with self._lock:
            if self._quiet.on or name not in self._files:
                return
            path, kept = self._files[name], self._uploaded.get(name)
        try:
            scn = kept if path is None else api.load_scenario(path)
        except Exception as exc:  # noqa: BLE001 - any failure is shown, never a traceback
            self._status.show_error(describe(exc))
            return
        self._on_scenario(scn, name)

    def _on_upload(self, event):
        """viser's upload callback (its thread pool): nothing may escape to the pool. A refused
        file's "File uploaded successfully" notice in the uploading page becomes the refusal."""
        try:
            value = event.target.value
            ok = self.load_uploaded(value.name, value.content)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Upload refused: {describe(exc)}")
            ok = False
        transfer = self._guard.take_transfer(event.client_id)
        if not ok:
            self._guard.replace_notice(event.client_id, transfer, self._status.error or "Upload refused")

    def load_uploaded(self, filename: str, content: bytes) -> bool:
        """Validate an uploaded TOML; on success make it the scenario, else show why (one line,
        naming the file) and change nothing. Never raises."""
        filename = one_line(filename, MAX_NAME_CHARS) or "(unnamed file)"
        if len(content) > MAX_UPLOAD_BYTES:
            self._status.show_error(too_big(filename, len(content)))
            return False
        try:
            with self._one_parse:
                scn = api.parse_scenario_text(content, source=filename, terrain_dir=api.SCENARIO_DIR)
                api.prepare(scn)  # roads and targets must fit the terrain
        except Exception as exc:  # noqa: BLE001 - RecursionError, MemoryError, OSError (rasterio), ...
            msg = describe(exc)
            if not msg.startswith(filename):
                msg = f"{filename}: {msg}"
            self._status.show_error(f"Upload refused: {msg}")
            return False
        name = UPLOADED + filename
        try:
            with self._lock:
                self._files[name] = None
                self._uploaded[name] = scn
                with self._quiet:
                    self.dropdown.options = tuple(self._files)
                    self.dropdown.value = name
                self._on_scenario(scn, name)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Upload refused: {filename}: {describe(exc)}")
            return False
        return True

    def _on_upload_4607(self, event):
        """viser's upload callback of the STANAG 4607 button (its thread pool): nothing escapes."""
        transfer = self._guard_4607.take_transfer(event.client_id)
        try:
            value = event.target.value
            ok = self.load_recording(value.name, value.content, notice=(event.client_id, transfer))
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Upload refused: {describe(exc)}")
            ok = False
        if not ok:
            self._guard_4607.replace_notice(event.client_id, transfer, self._status.error or "Upload refused")

    def load_recording(self, filename: str, content: bytes, notice=None) -> bool:
        """An uploaded STANAG 4607 file: refused at once over MAX_RECORDING_BYTES or empty (one
        line naming the file), else handed undecoded to ``on_recording``: the worker decodes it,
        and a file it refuses is shown as one line naming it (the page keeps what it showed;
        ``refused_later``). ``notice``: (client id, transfer id) of the upload, whose "File
        uploaded successfully" notice a refusal replaces. False when refused here. Never raises."""
        filename = one_line(filename, MAX_NAME_CHARS) or "(unnamed file)"
        if len(content) > MAX_RECORDING_BYTES:
            self._status.show_error(too_big(filename, len(content), MAX_RECORDING_BYTES, RECORDING_FILE))
            return False
        if self._on_recording is None:
            self._status.show_error(f"Upload refused: {filename}: this page does not take recorded data")
            return False
        try:
            recording = Recording(filename, content)
            recording.notice = notice
            self._on_recording(recording)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(f"Upload refused: {filename}: {describe(exc)}")
            return False
        return True

    def refused_later(self, recording: Recording, msg: str):
        """The worker refused a recording: its upload's notice in the uploading page becomes the
        refusal (on a thread of its own: the replacement sleeps)."""
        notice = getattr(recording, "notice", None)
        if notice is not None:
            threading.Thread(target=self._guard_4607.replace_notice, args=(*notice, msg), name="upload-refused",
                             daemon=True).start()

    def show_recording(self, recording: Recording | None, applies: str):
        """Say which recording the page estimates on, and which controls apply (hidden: none)."""
        if recording is None:
            self.recording_note.visible = False
            return
        self.recording_note.content = (f"**Recording**: {md_text(recording.name)} (choose a scenario above to go "
                                       f"back to its simulation).  \n{md_text(applies)}")
        self.recording_note.visible = True

    def download_toml(self, event):
        """The current settings (the scenario with the controls' values) as a scenario file."""
        try:
            scn, name = self._settings()
            text = api.scenario_to_toml(scn)
        except Exception as exc:  # noqa: BLE001
            self._status.show_error(describe(exc))
            return
        stem = Path(name.removeprefix(UPLOADED)).stem
        event.client.send_file_download(f"{stem}_settings.toml", text.encode())
