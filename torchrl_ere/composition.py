"""A command's config composed as Hydra composes it, with the check Hydra skips: below the commands and the
training package alike, so that both compose (``train``/``retrain``'s checks, ``training.sweeps``' job lister).
"""

from __future__ import annotations

import functools
from pathlib import Path

from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from torchrl_ere import CONFIG_DIR
from torchrl_ere.cli import did_you_mean, register_help_resolver

#: Composition errors (unknown key or option, a value of the wrong type) are user errors too.
CONFIG_ERRORS = (HydraException, OmegaConfBaseException)

def compose(overrides: list[str], config_name: str = "config", config_dir: str | None = None) -> DictConfig:
    """The config Hydra would compose for ``overrides`` (``hydra.*`` left out but ``hydra.searchpath``), with
    the run folder; ``config_dir``: a ``--config-dir`` searched after the packaged configs, as Hydra does."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_help_resolver()  # the config's hydra.help.template uses it
    kept = [o for o in overrides if not o.startswith("hydra.") or o.startswith("hydra.searchpath=")]
    if config_dir is not None:
        kept.append(search_path_override(config_dir))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = hydra_compose(config_name, overrides=kept, return_hydra_config=True)
        check_options(cfg, kept, config_name)
    check_used(cfg, kept)
    return cfg


def check_used(cfg: DictConfig, overrides: list[str]) -> None:
    """No override sets a group or key that the chosen revision does not read (``memory=...`` under NECSA, whose
    memory is its own table; ``revision.k=5`` with no revision): it would be silently ignored."""
    if "revision" not in cfg or not isinstance(cfg.revision.get("mode"), str):
        return
    from omegaconf import OmegaConf

    from torchrl_ere.ere.config import RevisionConfig, memory_config

    if "memory" in cfg:  # an open group: its keys are checked here, not by the root schema (an appended key survives)
        memory_config(OmegaConf.to_container(cfg.memory, resolve=False))
    mode = cfg.revision.mode
    ignored = RevisionConfig(mode=mode).ignored()
    for override in overrides:
        key = override.lstrip("+~").partition("=")[0]
        unused = next((prefix for prefix in ignored if key == prefix or key.startswith(prefix + ".")), None)
        if unused is not None:
            raise ValueError(f"{override}: revision mode {mode!r} does not use {unused}, so it would be ignored; "
                             f"drop it{' (NECSA keeps its own table: revision.necsa.*)' if mode == 'necsa' else ''}")


def check_options(cfg: DictConfig, overrides: list[str], config_name: str) -> None:
    """Each ``group=option`` of ``overrides`` names an option that exists (while Hydra composes): Hydra skips a
    missing option of an optional group, so ``method=nope`` would train the default method."""
    choices = cfg.hydra.runtime.choices
    search_path = tuple(o for o in overrides if o.startswith("hydra.searchpath="))
    for override in overrides:
        group = override.lstrip("+").partition("=")[0]
        if group in choices and not group.startswith("hydra"):
            options = group_options_on(group, config_name, search_path)
            choice = choices[group]
            if choice not in options:
                raise ValueError(f"{override}: {group} has no option {choice!r}{did_you_mean(choice, options)}; "
                                 f"its options: {', '.join(sorted(options))}")


@functools.lru_cache(maxsize=None)
def group_options_on(group: str, config_name: str, search_path: tuple[str, ...]) -> tuple[str, ...]:
    """The options of ``group`` on the packaged configs plus ``search_path`` (``hydra.searchpath=`` overrides),
    as Hydra's config loader lists them; while Hydra is initialised, once per group (a sweep composes many jobs)."""
    from hydra.core.global_hydra import GlobalHydra

    loader = GlobalHydra.instance().config_loader()
    return tuple(loader.get_group_options(group, config_name=config_name, overrides=list(search_path)))


def search_path_override(config_dir: str) -> str:
    """``hydra.searchpath=[...]`` adding ``config_dir`` (what ``--config-dir`` does) to a composition."""
    path = Path(config_dir).expanduser().absolute()
    if not path.is_dir():
        raise NotADirectoryError(f"--config-dir {config_dir}: no such folder")
    return f"hydra.searchpath=['file://{path}']"
