"""The README's Python example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(data_samples, monkeypatch):
    (code,) = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    monkeypatch.chdir(data_samples.parent)
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert namespace["labels"].counts["proposals"] > 0
