"""One writer per run directory (agents/run_lock.py): a second process is refused while the
first holds the lock, even paused (SIGSTOP); a waiting retry takes the directory once the
holder is gone; a stale attempt's token is fenced out, and its checks fail once its trial is
no longer its own. Real processes and real flock, no mocks."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from agents.run_lock import FENCE_NAME, RunLock, RunTaken
from agents.training import check_new_run_dir
from configs.schema import ConfigError
from tests.conftest import ROOT

HOLDER = (
    "import sys, time\n"
    "from agents.run_lock import RunLock\n"
    "lock = RunLock(sys.argv[1], token=int(sys.argv[2]))\n"
    "lock.acquire()\n"
    "print('held', flush=True)\n"
    "time.sleep(60)\n"
)


def hold(run: Path, token: int) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(run), str(token)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_paused_holder_keeps_the_directory_and_a_retry_takes_it_once_it_is_gone(tmp_path: Path):
    run = tmp_path / "trial-0000"
    first = hold(run, token=0)
    try:
        first.send_signal(signal.SIGSTOP)  # paused, as a worker past its heartbeat's grace
        with pytest.raises(ConfigError, match=rf"being written by .*:{first.pid}; a run directory has one"):
            RunLock(run).acquire()
        retry = RunLock(run, token=1, wait=True)
        taker = threading.Thread(target=retry.acquire)
        taker.start()
        taker.join(1.5)
        assert taker.is_alive()  # waits: the paused holder still has the lock
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        taker.join(10)
        assert not taker.is_alive()
        assert json.loads((run / FENCE_NAME).read_text())["token"] == 1
        retry.check()  # its own
        retry.release()
    finally:
        first.kill()
        first.wait()
    with pytest.raises(RunTaken, match="token 1 > 0"):  # the paused attempt, awake and late
        RunLock(run, token=0).acquire()
    assert json.loads((run / FENCE_NAME).read_text())["token"] == 1  # it wrote nothing
    check_new_run_dir(run)  # the lock's own files are no run: --out may use the directory


def test_a_writer_whose_trial_or_fence_is_taken_stops_at_its_next_check(tmp_path: Path):
    mine = {"running": True}
    lock = RunLock(tmp_path / "run", token=3, still_mine=lambda: mine["running"])
    lock.acquire()
    lock.check()
    mine["running"] = False  # the study gave the trial to another worker
    with pytest.raises(RunTaken, match="given to another worker"):
        lock.check()
    mine["running"] = True
    (tmp_path / "run" / FENCE_NAME).write_text(json.dumps({"token": 4}))  # a later attempt's
    with pytest.raises(RunTaken, match="token 4"):
        lock.check()
    lock.release()
