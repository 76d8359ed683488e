"""Sweep presets: each expands to the paper's jobs and every job composes (as Hydra's ``--cfg job``)."""

from __future__ import annotations

import itertools

import pytest

from torchrl_ere.training.config import method_name
from torchrl_ere.training.sweeps import (compose_job, job_swept_overrides, presets, run_label, sweep_config, sweep_jobs,
                                        swept_keys)

GAMES = ["YouShallNotPassHumans", "KickAndDefend", "SumoAnts", "SumoHumans"]
SEEDS = [str(s) for s in range(5)]
# preset -> its swept keys and values, in launch order (the last key varies fastest)
EXPECTED = {
    "table5_6": {"env": GAMES, "method": ["ere", "ppo", "guo", "wu"], "seed": SEEDS},
    "table8": {"env": GAMES, "method": ["ppo", "ere", "necsa"], "seed": SEEDS},
    "table9": {"env": GAMES, "revision.k": ["1", "3", "5", "7", "10", "20"], "seed": SEEDS},
    "table10": {"env": GAMES, "revision": ["ere", "ere_historical_score"], "seed": SEEDS},
    "table11": {"env": GAMES, "revision": ["ere", "ere_all_case"], "seed": SEEDS},
    "figure10": {"env": GAMES, "revision.group_size": ["50", "100", "150", "200", "300"], "seed": SEEDS},
    "figure11": {"env": ["YouShallNotPassHumans", "KickAndDefend"], "revision": ["ere", "none"],
                 "objective": ["guo", "wu"], "seed": SEEDS},
}
COUNTS = {"table5_6": 80, "table8": 60, "table9": 120, "table10": 40, "table11": 40, "figure10": 100, "figure11": 40}


def _check(job: list[str]) -> None:
    cfg = compose_job(job)
    values = dict(o.split("=", 1) for o in job)
    assert cfg.experiment.total_frames == 20_000_000 and cfg.experiment.frames_per_batch == 16_384  # experiment=paper
    assert cfg.env.name == values["env"] and str(cfg.seed) == values["seed"]
    if "method" in values:
        assert method_name(cfg) == values["method"]
    for key in ("revision.k", "revision.group_size"):
        if key in values:
            assert str(getattr(cfg.revision, key.split(".")[1])) == values[key]
    if "revision" in values:
        assert cfg.revision.name == values["revision"]
    if "objective" in values:
        assert cfg.objective.name == values["objective"]


@pytest.mark.parametrize("preset", sorted(EXPECTED))
def test_preset_expands_to_the_papers_jobs(preset):
    assert preset in presets()
    jobs = sweep_jobs([f"sweep={preset}"])
    expected = [[f"{k}={v}" for k, v in zip(EXPECTED[preset], combo)] + [f"sweep={preset}"]
                for combo in itertools.product(*EXPECTED[preset].values())]
    assert len(jobs) == COUNTS[preset] and jobs == expected
    _check(jobs[-1])  # the slow test composes every job


def test_command_line_overrides_replace_the_presets_values():
    jobs = sweep_jobs(["sweep=table8", "seed=0", "env=SumoAnts", "experiment=smoke"])
    assert [j[1] for j in jobs] == ["method=ppo", "method=ere", "method=necsa"]
    cfg = compose_job(jobs[2])
    assert cfg.experiment.total_frames == 2000 and cfg.revision.mode == "necsa" and cfg.env.name == "SumoAnts"


@pytest.mark.parametrize("launcher, target", [("basic", "BasicLauncher"), ("joblib", "JoblibLauncher"),
                                              ("submitit_slurm_cluster", "SlurmLauncher")])
def test_presets_run_with_the_basic_joblib_and_slurm_launchers(launcher, target):
    if launcher != "basic":
        pytest.importorskip("hydra_plugins.hydra_joblib_launcher" if launcher == "joblib"
                            else "hydra_plugins.hydra_submitit_launcher")
    overrides = ["sweep=table8", f"hydra/launcher={launcher}"]
    assert sweep_config(overrides).hydra.launcher._target_.endswith(target)
    assert len(sweep_jobs(overrides)) == 60


@pytest.mark.slow
def test_every_setting_of_every_preset_composes():
    """Each preset's settings (its swept values other than env and seed, every combination of them) and each of its
    games compose: 45 compositions at ~0.3 s. Hydra composes every job itself before launching any, and
    ``python -m torchrl_ere.training.sweeps sweep=<preset>`` composes all of a preset's jobs."""
    for preset in sorted(EXPECTED):
        settings, games = set(), set()
        for job in sweep_jobs([f"sweep={preset}"]):
            setting = tuple(o for o in job if not o.startswith(("seed=", "env=")))
            if setting in settings and job[0] in games:
                continue
            settings.add(setting)
            games.add(job[0])
            _check(job)


def test_run_labels_carry_the_values_the_sweep_varies():
    cfg = compose_job(["experiment=smoke", "revision.k=1", "revision.eps=0.05"])
    assert run_label(cfg, []) == "SumoAnts__ere__zoo1__seed0"  # a single run: the name train always printed
    assert run_label(cfg, ["revision.k=1", "revision.eps=0.05"]) == "SumoAnts__ere__zoo1__seed0__k=1,eps=0.05"
    # What the name already says (game, method, victim, seed, the preset) is not repeated; a shortened key
    # that two swept keys share stays whole.
    assert run_label(cfg, ["env=SumoAnts", "method=ere", "seed=0", "sweep=table9", "memory=lstm"]) == \
        "SumoAnts__ere__zoo1__seed0__memory=lstm"
    assert run_label(cfg, ["revision.eps=0.05", "objective.eps=0.2"]) == \
        "SumoAnts__ere__zoo1__seed0__revision.eps=0.05,objective.eps=0.2"
    # Every job of a sweep gets its own name.
    jobs = sweep_jobs(["revision.k=1,3", "revision.eps=0.05,0.1", "experiment=smoke"])
    keys = swept_keys(["revision.k=1,3", "revision.eps=0.05,0.1", "experiment=smoke"])
    assert keys == ["revision.k", "revision.eps"]
    names = {run_label(compose_job(job), [o for o in job if o.split("=")[0] in keys]) for job in jobs}
    assert len(names) == len(jobs) == 4 and "SumoAnts__ere__zoo1__seed0__k=3,eps=0.1" in names
    # A preset's params count, and a command-line value replaces the preset's (seed=0: not swept).
    assert swept_keys(["sweep=table9", "seed=0"], {"env": "SumoAnts", "revision.k": "1,3", "seed": "0,1"}) == \
        ["revision.k"]


def test_a_multirun_job_finds_its_swept_overrides(tmp_path):
    """Inside a job: the keys its sweep varies, from the sweep's multirun.yaml (Hydra writes it first)."""
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    sweep = tmp_path / "multirun"
    (sweep / "1").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {"task": ["revision.k=1,3", "experiment=smoke"]},
                                               "sweeper": {"params": None}}}), sweep / "multirun.yaml")
    job = OmegaConf.create({"mode": RunMode.MULTIRUN, "runtime": {"output_dir": str(sweep / "1")},
                            "overrides": {"task": ["revision.k=3", "experiment=smoke"]}})
    assert job_swept_overrides(job) == ["revision.k=3"]
    job.mode = RunMode.RUN
    assert job_swept_overrides(job) == []
    assert job_swept_overrides() == []  # no Hydra job in this process
