"""The README's Python API example runs as printed: ``import design``, ``from qlqg import cosim`` and the stages behind them."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _api_block():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    api = [b for b in blocks if "from qlqg import cosim" in b]
    assert len(api) == 1, "the README's Python API example (from qlqg import cosim) is not found once"
    return api[0]


def test_the_readme_python_api_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)                 # it writes build/design.json and the FMUs under build/
    scope = {}
    exec(compile(_api_block(), "README.md", "exec"), scope)
    printed = capsys.readouterr().out
    assert "overshoot_pct" in printed            # the step metrics of the co-simulation
    assert (tmp_path / "build" / "ServoLoop.ssp").is_file()
    assert scope["K"].ninputs == 1 and scope["Kq"].nstates == 4
    assert len(scope["res"]["time"]) > 100
