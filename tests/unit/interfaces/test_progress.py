"""Progress that reaches a log (issue 19 item 5): a heartbeat line off a terminal, silence when quiet."""

import io
import re
import time

from netbarrier.interfaces.progress import PhaseReporter


def test_off_a_terminal_a_heartbeat_names_the_phase_progress_and_time_left():
    stream = io.StringIO()
    reporter = PhaseReporter(quiet=False, interval=0.05, stream=stream, tty=False)
    reporter("model", "m: 4 instances")
    bar = reporter.bar(4, "local problems")
    assert bar is reporter
    bar.update(1)
    time.sleep(0.25)
    bar.update(1)
    time.sleep(0.15)
    reporter.close()
    lines = stream.getvalue().splitlines()
    assert re.fullmatch(r"\[\s*\d+\.\d s\] model: m: 4 instances", lines[0])
    beats = [line for line in lines[1:] if "local problems:" in line]
    assert len(beats) >= 2  # at least one line per interval of silence
    assert any(re.search(r"local problems: [12]/4 done, \d+\.\d s in this phase, about \d+ s left", b) for b in beats)
    count = len(stream.getvalue().splitlines())
    time.sleep(0.15)
    assert len(stream.getvalue().splitlines()) == count  # closed: no more lines


def test_quiet_prints_nothing_and_a_terminal_gets_no_heartbeat():
    quiet = io.StringIO()
    reporter = PhaseReporter(quiet=True, interval=0.01, stream=quiet, tty=False)
    reporter("model", "x")
    assert reporter.bar(3, "local problems") is None
    time.sleep(0.05)
    assert quiet.getvalue() == ""
    terminal = io.StringIO()
    reporter = PhaseReporter(quiet=False, interval=0.01, stream=terminal, tty=True)
    reporter("Monte Carlo", "10 runs")
    time.sleep(0.05)
    reporter.close()
    assert terminal.getvalue().count("\n") == 1 and "Monte Carlo: 10 runs" in terminal.getvalue()


def test_a_closed_stream_stops_the_heartbeat_instead_of_raising():
    stream = io.StringIO()
    reporter = PhaseReporter(quiet=False, interval=0.02, stream=stream, tty=False)
    stream.close()
    time.sleep(0.1)
    assert reporter.stopped
