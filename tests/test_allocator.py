"""The CPU-heavy entry points re-execute under tcmalloc, keeping freed memory and asking for huge pages."""

import os
import subprocess
import sys

from polarnet_ms.allocator import MEMORY_ENV, tcmalloc_library

SCRIPT = """
import os
from polarnet_ms.allocator import reexec_with_tcmalloc, tcmalloc_loaded
reexec_with_tcmalloc()
print(tcmalloc_loaded(), os.environ["TCMALLOC_RELEASE_RATE"], os.environ["THP_MEM_ALLOC_ENABLE"])
"""


def _run(tmp_path, **env):
    script = tmp_path / "entry.py"
    script.write_text(SCRIPT)
    clean = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", *MEMORY_ENV)}
    out = subprocess.run([sys.executable, str(script)], env={**clean, **env}, capture_output=True, text=True,
                         check=True)
    return out.stdout.split()


def test_reexec_loads_tcmalloc_with_the_memory_settings(tmp_path):
    assert tcmalloc_library() is not None, "scripts/setup.sh installs tcmalloc"
    assert _run(tmp_path) == ["True", "0", "1"]


def test_settings_already_in_the_environment_are_kept(tmp_path):
    assert _run(tmp_path, TCMALLOC_RELEASE_RATE="2", THP_MEM_ALLOC_ENABLE="0") == ["True", "2", "0"]
