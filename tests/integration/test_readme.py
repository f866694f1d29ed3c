"""The README's commands stay true: CI runs the README's test command verbatim."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    command = "python3 -m venv .venv && .venv/bin/pip install -e '.[test]' && .venv/bin/python -m pytest"
    assert command in readme and command in ci


def test_readme_main_command_runs_the_bundled_example():
    readme = (ROOT / "README.md").read_text()
    first = ("python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/netbarrier run "
             "examples/acc_platoon_estimated.toml")
    assert first in readme
    assert readme.index(first) < readme.index("pip install -e '.[test]'")
    assert (ROOT / "examples" / "acc_platoon_estimated.toml").exists()


def test_readme_python_example_runs(monkeypatch, capsys):
    """The "Use from Python" block of the README, executed as written (from the repository root)."""
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Use from Python"):]
    code = section[section.index("```python") + len("```python"):section.index("```", section.index("```python") + 3)]
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("verified ") and "unsafe_before_exit" in out[0]
