"""The compiled engine's cache stamp on a fresh install: the cache numba writes on the first run survives the second.

compiled/_numba.py clears this package's numba cache when the kernel sources change, recognised by a
stamp file in ``compiled/__pycache__``. On a fresh tree (no ``__pycache__``, e.g. an install built with
PYTHONDONTWRITEBYTECODE=1) the stamp must still be written at the first import; otherwise the second
import takes the cache the first run wrote for a stale one, deletes it and compiles again.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ftquad_control", "ftquad_sim", "ftquad_msgs_py")


def _import_numba_module(tree: Path) -> None:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
               PYTHONPATH=os.pathsep.join(str(tree / p) for p in PACKAGES))
    env.pop("NUMBA_CACHE_DIR", None)
    subprocess.run([sys.executable, "-c", "import ftquad_control.compiled._numba"], env=env, check=True,
                   capture_output=True, timeout=120)


def test_first_import_of_a_fresh_tree_stamps_the_cache_so_the_second_keeps_it(tmp_path):
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "ftquad_control" / "ftquad_control" / "compiled" / "__pycache__"
    assert not cache.exists()
    _import_numba_module(tmp_path)
    assert (cache / "ftquad_kernels.stamp").is_file()
    compiled = cache / "law_kernel.control-1.py311.nbi"  # what numba's first run leaves there
    compiled.write_bytes(b"cached machine code index")
    _import_numba_module(tmp_path)
    assert compiled.exists(), "the second import cleared the cache the first run wrote"
    # and a changed kernel source still clears it
    kernel = tmp_path / "ftquad_control" / "ftquad_control" / "compiled" / "law_kernel.py"
    kernel.write_text(kernel.read_text() + "\n# changed\n")
    _import_numba_module(tmp_path)
    assert not compiled.exists()
