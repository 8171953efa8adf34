"""numba for the package: the compiled-code cache folder and its failures.

Imported (for its effect) by every module of the package that defines a cached compiled function,
before the first one is defined: numba reads the cache folder when a function is decorated. Kept
out of ``hover_twin/__init__.py`` so that importing the package (and the ``hover-twin`` entry point,
which installs its signal handling first) does not load numba.
"""

import atexit
import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import numba
from numba.core import caching


def _compiled_code_cache() -> None:
    """Keep numba's machine code in a folder named after the compiled sources.

    numba re-compiles a cached function when its own file changes, not when a function it calls
    (and inlines) changes in another file: after an edit or an upgrade the cache could run old code
    without a word. So the cache lives under NUMBA_CACHE_DIR (or ~/.cache/hover_twin/numba) in a
    subfolder named by a digest of every module of the package (compiled code is spread over
    them and reads constants of others); any change starts a fresh cache.
    """
    package = Path(__file__).resolve().parent
    sources = sorted(package.rglob("*.py"))
    digest = hashlib.sha256()
    for path in sources:
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "hover_twin", "numba")
    folder = os.path.join(base, f"{numba.__version__}-{digest.hexdigest()[:16]}")
    try:
        os.makedirs(folder, exist_ok=True)
        usable = os.access(folder, os.W_OK)
    except OSError:
        usable = False
    if not usable:
        # numba would fall back to __pycache__ beside the sources, where the digest does not
        # protect it: compile into a folder of this process instead (removed at exit)
        folder = tempfile.mkdtemp(prefix="hover_twin-numba-")
        atexit.register(shutil.rmtree, folder, True)
    numba.config.CACHE_DIR = folder


def _cache_writes_may_fail() -> None:
    """A cache file that cannot be written (a full disk, a file size limit) costs only the cache:
    the compiled function runs anyway, as numba already has it on Windows (its guard against
    spurious I/O errors around a save, widened here to every OSError; numba's own caches in the
    same process get the same guard). Without this, the first run on a full disk ended in
    numba's traceback."""
    @contextlib.contextmanager
    def ignore_failed_save(self):
        try:
            yield
        except OSError:
            pass

    if hasattr(caching.Cache, "_guard_against_spurious_io_errors"):
        caching.Cache._guard_against_spurious_io_errors = ignore_failed_save


_compiled_code_cache()
_cache_writes_may_fail()
