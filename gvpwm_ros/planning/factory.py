"""Build any planner by name, with the shipped checkpoints by default: what `gvpwm eval` and planner_node call."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from gvpwm_ros.planning.base import Planner

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
METHODS = ("gvpwm", "mpc_cem", "mpc_gd", "unipi")


def checkpoint_path(name: str | Path) -> Path:
    """A checkpoint given as a path, or as the bare name of a shipped one (gvpwm_ros/checkpoints/<name>.pt)."""
    path = Path(name)
    if not path.exists() and path.suffix == "" and len(path.parts) == 1:
        return CHECKPOINT_DIR / f"{path}.pt"
    return path


def default_checkpoint(env: str, kind: str = "wm") -> Path:
    """Shipped checkpoint paths: gvpwm_ros/checkpoints/<env>_wm.pt (world model), <env>_idm.pt (UniPi)."""
    return CHECKPOINT_DIR / f"{env}_{kind}.pt"


def resolve_checkpoint(name_or_path: str | Path) -> Path:
    """A checkpoint path as given, or, for a bare name of a shipped one (no folder, no suffix), its file:
    "pusht_wm_anylook" -> gvpwm_ros/checkpoints/pusht_wm_anylook.pt."""
    path = Path(name_or_path)
    if not path.suffix and path.parent == Path(".") and (CHECKPOINT_DIR / f"{path}.pt").is_file():
        return CHECKPOINT_DIR / f"{path}.pt"
    return path


def make_planner(method: str, env: str, horizon: int, world_model=None, idm: str | Path | None = None,
                 ablation: str | None = None, overrides: dict | None = None, preset: str = "tuned") -> Planner:
    """A planner for (env, horizon).

    method: gvpwm | mpc_cem | mpc_gd | unipi. world_model: a loaded model, a checkpoint path or a shipped
    checkpoint's name (resolve_checkpoint; default: the shipped <env>_wm).
    ablation: a key of planning.config.ABLATIONS (gvpwm only). preset: GVP-WM's configuration the ablation and
    overrides start from, "tuned" (planning.config.tuned_config, for the shipped world models) or "paper"
    (Appendix C); the baselines have one configuration each and ignore it. overrides: config fields to change, by
    name; an unknown name is an error (nothing is silently ignored)."""
    if method not in METHODS:
        raise ValueError(f"unknown planner method {method!r}: expected one of {', '.join(METHODS)}")
    if ablation is not None and method != "gvpwm":
        raise ValueError(f"ablations apply to gvpwm only, not {method}")
    from gvpwm_ros.planning.config import check_preset

    check_preset(preset)
    if method == "unipi":
        from gvpwm_ros.planning.unipi import UniPiPlanner

        if overrides:
            raise ValueError(f"unipi has no parameters to override, got {sorted(overrides)}")
        return UniPiPlanner.from_checkpoint(idm or default_checkpoint(env, "idm"))

    from gvpwm_ros.planning.cem import CEMPlanner
    from gvpwm_ros.planning.config import CEMConfig, GDConfig, preset_config, with_ablation
    from gvpwm_ros.planning.gd import GDPlanner
    from gvpwm_ros.planning.gvpwm import GVPWMPlanner
    from gvpwm_ros.world_model.model import load_checkpoint

    if world_model is None or isinstance(world_model, (str, Path)):
        world_model, _ = load_checkpoint(resolve_checkpoint(world_model) if world_model
                                         else default_checkpoint(env, "wm"))
    if method == "gvpwm":
        config = preset_config(preset, env, horizon)
        if ablation:
            config = with_ablation(config, ablation)
        return GVPWMPlanner(world_model, _override(config, overrides))
    if method == "mpc_cem":
        config = CEMConfig(iterations=30 if env == "pusht" else 10)
        return CEMPlanner(world_model, _override(config, overrides))
    return GDPlanner(world_model, _override(GDConfig(), overrides))


def _override(config, overrides: dict | None):
    if not overrides:
        return config
    names = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {type(config).__name__} parameter(s) {unknown}; known: {sorted(names)}")
    return dataclasses.replace(config, **overrides)
