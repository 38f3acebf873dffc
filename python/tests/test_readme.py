"""The README's "From Python" example runs as printed."""

import re

from conftest import REPO


def test_readme_example_runs(bin_dir, tmp_path, monkeypatch, capsys):
    text = (REPO / "README.md").read_text()
    section = text[text.index("## From Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.setenv("LOCALGAMES_BIN_DIR", str(bin_dir))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenarios").symlink_to(REPO / "scenarios")
    exec(compile(code, "README.md (From Python)", "exec"), {})
    out = capsys.readouterr().out
    assert out.startswith("converged ")
    assert (tmp_path / "runs" / "grid3x3-nn-p2-s1" / "log.bin").is_file()
