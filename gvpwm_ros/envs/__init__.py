"""Simulators with a Gymnasium API: Push-T (pymunk) and Wall, as in DINO-WM / GVP-WM.

    env = gvpwm_ros.envs.make("pusht", resolution=64)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

from typing import Any

ENV_NAMES = ("pusht", "wall")


def make(name: str, **config: Any):
    """Create a simulator by name; `config` holds its config dataclass fields (e.g. resolution=64)."""
    if name == "pusht":
        from gvpwm_ros.envs.pusht import PushTEnv

        return PushTEnv(**config)
    if name == "wall":
        from gvpwm_ros.envs.wall import WallEnv

        return WallEnv(**config)
    raise ValueError(f"unknown env {name!r}: expected one of {', '.join(ENV_NAMES)}")


def _register() -> None:
    """Also reachable through gymnasium: gymnasium.make("gvpwm/PushT-v0", resolution=96)."""
    import gymnasium

    for env_id, entry in (("gvpwm/PushT-v0", "gvpwm_ros.envs.pusht:PushTEnv"), ("gvpwm/Wall-v0", "gvpwm_ros.envs.wall:WallEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry)


_register()
