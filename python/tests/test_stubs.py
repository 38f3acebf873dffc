"""The stubs (python/localgames.pyi) agree with the module: mypy's stubtest."""

import subprocess
import sys

from conftest import need


def test_stubs_match_the_module(tmp_path):
    try:
        import mypy  # noqa: F401
    except ImportError:
        need(False, "no mypy (pip install mypy) for stubtest")
    allow = tmp_path / "allowlist.txt"
    # The extension module inside the package (maturin's layout: localgames/localgames.*.so).
    allow.write_text("localgames.localgames\n")
    done = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "localgames", "--allowlist", str(allow),
         "--ignore-disjoint-bases"],
        capture_output=True, text=True, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stdout + done.stderr
