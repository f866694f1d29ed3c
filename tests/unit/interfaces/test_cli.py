"""The console script: version, help, smoke run and exit codes."""

import json

from netbarrier import __version__
from netbarrier.interfaces.cli import main


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert __version__ in capsys.readouterr().out
    assert main([]) == 2  # no sub-command is a usage error: the help goes to stderr
    err = capsys.readouterr().err
    assert "smoke" in err and "check" in err and "a sub-command is required" in err


def test_smoke_certifies(capsys):
    assert main(["smoke", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["status"] == "verified"
    assert 2.41 < summary["certified_lower_bound"] < 2.4197


def test_bad_input_exit_codes(capsys):
    assert main(["no-such-command"]) == 2
    assert main(["smoke", "--solver", "sedumi"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'sedumi'" in err and "Traceback" not in err
