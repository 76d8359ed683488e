"""Grids beyond one process: a multirun through submitit's launchers (the ``launchers`` extra).

``hydra/launcher=submitit_local`` runs each job in a submitit job process, as Slurm would; the Slurm
launcher (``submitit_slurm_cluster``) is checked up to what it hands ``sbatch``, without a cluster.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("hydra_plugins.hydra_submitit_launcher")

REPO = Path(__file__).resolve().parents[1]
#: Two tiny smoke jobs against the lifeless victim: 2 iterations of 100 frames each.
TINY_SWEEP = ["-m", "experiment=smoke", "victim=zero", "seed=0,1", "experiment.total_frames=200",
              "experiment.frames_per_batch=100"]


def train(*args: str, cwd: Path, env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", **(env or {})}
    return subprocess.run([sys.executable, "-m", "torchrl_ere.train", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.slow
def test_a_multirun_through_submitit_local_trains_every_job_in_its_own_job_process(tmp_path):
    sweep = tmp_path / "multirun"
    res = train(*TINY_SWEEP, "hydra/launcher=submitit_local", f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    for job in ("0", "1"):
        assert (sweep / job / "checkpoint.pt").is_file()
        rows = [json.loads(line) for line in (sweep / job / "metrics.jsonl").read_text().splitlines()]
        assert [row["train/frames"] for row in rows] == [100, 200]
        assert f"SumoAnts__ere__zero__seed{job}] final" in (sweep / job / "train.log").read_text()
    # Each job trained in a submitit job process of its own: its log (a folder per job id) has its final line.
    logs = [p.read_text() for p in sweep.glob(".submitit/*/*_0_log.out")]
    assert sorted([s for s in (0, 1) if f"__seed{s}] final" in log] for log in logs) == [[0], [1]], logs


def test_the_slurm_launcher_submits_one_job_array_of_the_sweeps_jobs(tmp_path):
    """What ``submitit_slurm_cluster`` hands ``sbatch``: an ``sbatch`` stand-in keeps the script and refuses it."""
    from submitit.core.utils import DelayedSubmission

    bin_dir, script = tmp_path / "bin", tmp_path / "submitted.sh"
    bin_dir.mkdir()
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 1\n")  # submitit only looks for it: "am I on a cluster"
    (bin_dir / "sbatch").write_text(f'#!/bin/sh\ncp "$1" {script}\necho "sbatch: no cluster here" >&2\nexit 1\n')
    for tool in ("srun", "sbatch"):
        (bin_dir / tool).chmod(0o755)
    sweep = tmp_path / "multirun"
    # device=cuda: the jobs run on the cluster's nodes, so the submitting machine's lack of CUDA is not checked.
    res = train(*TINY_SWEEP, "device=cuda", "hydra/launcher=submitit_slurm_cluster", "hydra.launcher.partition=cpu",
                f"hydra.sweep.dir={sweep}", cwd=tmp_path, env={"PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"})
    assert res.returncode != 0 and "sbatch: no cluster here" in res.stderr, res.stderr[-3000:]
    lines = script.read_text().splitlines()
    folder = sweep / ".submitit"
    for line in ("#SBATCH --array=0-1%2", "#SBATCH --cpus-per-task=9", "#SBATCH --mem=16GB", "#SBATCH --nodes=1",
                 "#SBATCH --ntasks-per-node=1", "#SBATCH --partition=cpu", "#SBATCH --time=2880",
                 "#SBATCH --job-name=train", "#SBATCH --gpus-per-node=0", f"#SBATCH --output={folder}/%A_%a/%A_%a_0_log.out",
                 "export MUJOCO_GL=egl"):
        assert line in lines, (line, lines)
    assert lines[-1].startswith("srun --unbuffered") and lines[-1].endswith(
        f"{sys.executable} -u -m submitit.core._submit {folder}/%j"), lines[-1]
    # The array's tasks: one pickled call of the launcher per job, with that job's overrides.
    jobs = sorted(DelayedSubmission.load(p).args[0] for p in folder.glob("*.pkl"))
    assert [[o for o in job if o.startswith("seed=")] for job in jobs] == [["seed=0"], ["seed=1"]]
    assert all("device=cuda" in job and "victim=zero" in job for job in jobs)
