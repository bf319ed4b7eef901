"""numba's cache keyed by the kernel sources (core.kernels.cache_folder): a change to any module
that imports numba gives a new cache folder, so no cached kernel keeps a changed callee's old
code; other changes keep it; a user's NUMBA_CACHE_DIR is kept; stale folders are removed only beside
the project's own. Expected values: the folders and keys the functions are documented to give."""
import os

from checks import run_fresh
from core.kernels import cache_folder as kernel_cache


def _tree(tmp_path):
    (tmp_path / "kernels").mkdir()
    (tmp_path / "kernels" / "a.py").write_text("from numba import njit\n\n@njit\ndef f(x):\n    return x\n")
    (tmp_path / "b.py").write_text("X = 1\n")
    return tmp_path


def test_key_changes_with_a_kernel_source_and_only_then(tmp_path):
    root = _tree(tmp_path)
    k0 = kernel_cache.kernel_source_key(root)
    assert len(k0) == 16 and k0 == kernel_cache.kernel_source_key(root)
    (root / "b.py").write_text("X = 2\n")  # no kernel: the same folder
    assert kernel_cache.kernel_source_key(root) == k0
    (root / "kernels" / "a.py").write_text("from numba import njit\n\n@njit\ndef f(x):\n    return x + 1\n")
    k1 = kernel_cache.kernel_source_key(root)
    assert k1 != k0
    (root / "c.py").write_text("import numba\n")  # a new kernel module
    assert kernel_cache.kernel_source_key(root) not in (k0, k1)
    key = kernel_cache.kernel_source_key(root)
    assert kernel_cache.kernel_cache_dir(root) == root / "__pycache__" / f"numba-{key}"


def test_import_core_points_numba_at_the_keyed_folder_unless_the_user_chose():
    run_fresh("import os; os.environ.pop('NUMBA_CACHE_DIR', None)\n"
              "import core, numba\n"
              "from core.kernels.cache_folder import kernel_cache_dir\n"
              "assert numba.config.CACHE_DIR == str(kernel_cache_dir()), numba.config.CACHE_DIR\n")
    run_fresh("import os; os.environ['NUMBA_CACHE_DIR'] = '/tmp/users-own-numba-cache'\n"
              "import core, numba\n"
              "assert numba.config.CACHE_DIR == '/tmp/users-own-numba-cache', numba.config.CACHE_DIR\n")


def test_stale_folders_removed_beside_the_projects_own_only(tmp_path):
    root = _tree(tmp_path)
    current = kernel_cache.kernel_cache_dir(root)
    old = current.parent / "numba-0123456789abcdef"
    other = current.parent / "something-else"
    for d in (current, old, other):
        d.mkdir(parents=True)
    env = {"NUMBA_CACHE_DIR": str(current)}
    assert kernel_cache.remove_stale_caches(root, env) == [old]
    assert current.is_dir() and other.is_dir() and not old.exists()
    old.mkdir()
    assert kernel_cache.remove_stale_caches(root, {"NUMBA_CACHE_DIR": str(tmp_path / "mine")}) == []
    assert old.is_dir()  # the user's own cache in force: nothing touched


def test_use_kernel_cache_sets_only_an_unset_variable(tmp_path):
    env = {}
    assert kernel_cache.use_kernel_cache(env) == str(kernel_cache.kernel_cache_dir()) == env["NUMBA_CACHE_DIR"]
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    assert kernel_cache.use_kernel_cache(env) == str(tmp_path)
    assert os.environ["NUMBA_CACHE_DIR"]  # the test process itself runs with one
