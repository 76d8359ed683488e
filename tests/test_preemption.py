"""Runs that survive the cluster, end to end: a real ``torchrl_ere.train`` run (smoke scale, lifeless victim)
signalled, on a disk that fills up, and as a submitit job pre-empted mid-run; each resumed to its end.
The framework's own tests (stop signals, checkpoints by time, injected full disks) are in test_run_loop.py.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torchrl_ere.training.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]


# A real run: smoke scale against the lifeless victim, 8 iterations of 250 frames, checkpointed only at a stop
# (or at its end), so that what a signal saves is the signal's doing.
SMOKE = ["experiment=smoke", "victim=zero", "experiment.frames_per_batch=250", "experiment.total_frames=2000",
         "experiment.checkpoint_every=100"]


def train(*args: str, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}  # warnings shown: a semaphore leak is one
    return subprocess.Popen([sys.executable, "-m", "torchrl_ere.train", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def rows(run_dir: Path) -> list[int]:
    """The iterations in ``metrics.jsonl`` (a line being written as we read is left out)."""
    path = run_dir / "metrics.jsonl"
    lines = path.read_text().splitlines() if path.exists() else []
    return [int(json.loads(line)["train/iteration"]) for line in lines if line.endswith("}")]


def wait_for(proc: subprocess.Popen, ready) -> None:
    deadline = time.monotonic() + 240
    while not ready():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)


def signal_after(proc: subprocess.Popen, run_dir: Path, signum: int, iterations: int,
                 group: bool = False) -> tuple[float, str, str]:
    """Send ``signum`` once ``iterations`` iterations are logged (to the process group: a terminal's Ctrl-C);
    returns the seconds from the signal to the exit, and the output."""
    wait_for(proc, lambda: len(rows(run_dir)) >= iterations)
    sent = time.monotonic()
    (os.killpg if group else os.kill)(proc.pid, signum)
    out, err = proc.communicate(timeout=120)
    return time.monotonic() - sent, out, err


@pytest.mark.slow
def test_a_signalled_run_checkpoints_says_one_line_and_its_resume_command_finishes_it(tmp_path):
    run_dir = tmp_path / "run"
    proc = train(*SMOKE, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    waited, out, err = signal_after(proc, run_dir, signal.SIGTERM, iterations=2)
    assert proc.returncode == 143, err[-3000:]
    assert "Traceback" not in err and "leaked semaphore" not in err, err[-3000:]
    line = out.strip().splitlines()[-1]
    found = re.fullmatch(r"\[\S+\] stopped by SIGTERM at (\d+) of 2000 frames \(iteration (\d+), checkpointed; "
                         r"[\d.]+ s after the signal\); resume with: (.+)", line)
    assert found, out[-2000:]
    frames, iteration = int(found[1]), int(found[2])
    state = load_checkpoint(run_dir / "checkpoint.pt")
    assert (state["frames"], state["iteration"]) == (frames, iteration) == (250 * len(rows(run_dir)), rows(run_dir)[-1])
    assert waited < 60  # the iteration under way and a checkpoint: seconds at this scale

    command = shlex.split(found[3])
    assert command == ["python", "-m", "torchrl_ere.train", "resume=true", f"hydra.run.dir={run_dir}"]
    resumed = train(*command[3:], cwd=tmp_path)
    out, err = resumed.communicate(timeout=240)
    assert resumed.returncode == 0, err[-3000:]
    assert "final rates over the last" in out.strip().splitlines()[-1]
    assert rows(run_dir) == list(range(1, 9))  # every iteration logged once: no frames lost, none repeated
    assert load_checkpoint(run_dir / "checkpoint.pt")["frames"] == 2000


@pytest.mark.slow
def test_ctrl_c_is_one_line_and_exit_status_130(tmp_path):
    run_dir = tmp_path / "run"
    proc = train(*SMOKE, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    _, out, err = signal_after(proc, run_dir, signal.SIGINT, iterations=1, group=True)
    assert proc.returncode == 130 and "Traceback" not in err and "leaked semaphore" not in err, err[-3000:]
    assert re.search(r"stopped by SIGINT at \d+ of 2000 frames", out.strip().splitlines()[-1]), out[-2000:]
    assert load_checkpoint(run_dir / "checkpoint.pt")["iteration"] == rows(run_dir)[-1]


@pytest.fixture
def small_disk(tmp_path) -> Path:
    """A 16 MB tmpfs (needs root; skipped where ``mount`` is refused)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=True)


def fill(disk: Path) -> Path:
    """Fill ``disk`` up to its last byte with one file."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:
        for chunk in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    f.write(b"\0" * chunk)
            except OSError as err:
                assert err.errno == errno.ENOSPC
    return filler


@pytest.mark.slow
def test_a_full_disk_is_one_line_leaves_no_temporary_file_and_costs_nothing_once_freed(small_disk, tmp_path):
    run_dir = small_disk / "run"
    proc = train(*SMOKE, "experiment.checkpoint_every=1", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    wait_for(proc, (run_dir / "checkpoint.pt").exists)
    filler = fill(small_disk)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 2, err[-3000:]
    state = load_checkpoint(run_dir / "checkpoint.pt")
    assert re.fullmatch(rf"torchrl_ere.train: error: no space left on device writing {re.escape(str(run_dir))}/"
                        rf"(metrics.jsonl|checkpoint.pt); the last checkpoint \(iteration {state['iteration']}, "
                        rf"{state['frames']} frames\) is whole", err.strip()), err[-3000:]
    assert not (run_dir / "checkpoint.pt.tmp").exists()
    assert rows(run_dir) == list(range(1, len(rows(run_dir)) + 1))  # no torn row

    filler.unlink()
    resumed = train("resume=true", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    out, err = resumed.communicate(timeout=240)
    assert resumed.returncode == 0, err[-3000:]
    assert rows(run_dir) == list(range(1, 9)) and load_checkpoint(run_dir / "checkpoint.pt")["frames"] == 2000


def job_processes(folder: Path) -> list[int]:
    """The pids of submitit job processes (``submitit.core._submit``) working under ``folder``."""
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            cmdline = (proc / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if "submitit.core._submit" in cmdline and any(str(folder) in arg for arg in cmdline):
            pids.append(int(proc.name))
    return pids


@pytest.mark.slow
def test_a_preempted_submitit_job_is_requeued_and_resumes_by_itself(tmp_path):
    """submitit's protocol: SIGUSR2 to the job; the run checkpoints, submitit requeues, the job resumes."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    proc = train("-m", "hydra/launcher=submitit_local", *SMOKE, cwd=tmp_path)  # multirun/<time>/0, as users get it
    wait_for(proc, lambda: any(len(rows(run)) >= 2 for run in tmp_path.glob("multirun/*/0")))
    [run_dir] = tmp_path.glob("multirun/*/0")
    [job] = job_processes(run_dir.parent)
    os.kill(job, signal.SIGUSR2)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert rows(run_dir) == list(range(1, 9)) and load_checkpoint(run_dir / "checkpoint.pt")["frames"] == 2000
    [resume] = [json.loads(line) for line in (run_dir / "resumes.jsonl").read_text().splitlines()]
    log = "\n".join(p.read_text() for p in run_dir.parent.glob(".submitit/*/*_log.out"))
    stopped = re.findall(r"stopped by SIGUSR2 at (\d+) of 2000 frames", log)
    assert stopped == [str(resume["frames"])] and "resuming from" in log, log[-3000:]
    assert list(tmp_path.glob("multirun/*/0")) == [run_dir]  # the requeued job came back to its own folder
