"""The shipped world models, checked against freshly simulated frames and their manifests' figures."""

import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch

from gvpwm_ros.data.collect import rollout_episode
from gvpwm_ros.world_model.evaluate import load_probe, pose_errors
from gvpwm_ros.world_model.model import load_checkpoint

CKPT = Path(__file__).resolve().parent.parent / "gvpwm_ros" / "checkpoints"
FRESH_SEEDS = 2_400_000  # test-split seeds that no dataset or task set uses


def fresh_expert_frames(env: str, episodes: int = 4, steps: int = 150) -> list[dict]:
    return [rollout_episode(env, FRESH_SEEDS + i, steps, expert_fraction=1.0, resolution=64) for i in range(episodes)]


SHIPPED_WORLD_MODELS = ["pusht_wm", "wall_wm"]
SHIPPED_IDMS = ["pusht_idm", "wall_idm"]
SHIPPED_GENERATORS = ["pusht_videogen", "wall_videogen"]
SHIPPED_CAMERA_MODELS = ["pusht_wm_anylook"]  # Push-T through other cameras' looks (docs/models.md)


def test_package_data_ships_exactly_the_shipped_models():
    """pyproject.toml's package data names each shipped model (.pt and .json manifest, the probes .pt only) and no
    other checkpoint, and every file it names is there."""
    pyproject = tomllib.loads((CKPT.parent.parent / "pyproject.toml").read_text())
    data = pyproject["tool"]["setuptools"]["package-data"]["gvpwm_ros"]
    listed = {entry.removeprefix("checkpoints/") for entry in data if entry.startswith("checkpoints/")}
    expected = {f"{n}{ext}" for n in SHIPPED_WORLD_MODELS + SHIPPED_IDMS + SHIPPED_GENERATORS + SHIPPED_CAMERA_MODELS
                for ext in (".pt", ".json")}
    expected |= {f"{n.replace('_wm', '_probe')}.pt" for n in SHIPPED_WORLD_MODELS}
    assert listed == expected
    assert all((CKPT / name).is_file() for name in listed)


@pytest.mark.parametrize("name", SHIPPED_WORLD_MODELS)
def test_shipped_world_model_matches_its_manifest(name):
    """Each shipped world model on fresh expert episodes, against its manifest's wm-eval figures."""
    torch.set_num_threads(1)
    env = name.split("_")[0]
    manifest = json.loads((CKPT / f"{name}.json").read_text())
    path = CKPT / manifest["checkpoint"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == manifest["sha256"]
    model, _ = load_checkpoint(path)
    assert manifest["probe"] == f"{env}_probe.pt"
    probe = load_probe(CKPT / manifest["probe"])
    assert (CKPT / manifest["checkpoint"]).stat().st_size <= 20 * 1024 * 1024
    eps = fresh_expert_frames(env)
    with torch.no_grad():
        frozen, truth, pred5, truth5 = [], [], [], []
        h, k = model.history, model.frameskip
        for ep in eps:
            z = model.encode(torch.from_numpy(ep["obs"]), torch.from_numpy(ep["proprio"]))
            frozen.append(probe(z[:, : model.visual_dim]).numpy())
            truth.append(ep["state"])
            # 5-step open-loop predictions from real 3-frame histories.
            starts = np.arange(0, len(ep["obs"]) - (h + 4) * k - 1, 7)
            frames = starts[:, None] + k * np.arange(h + 5)[None]
            steps = starts[:, None] + np.arange((h + 4) * k)[None]
            a = model.normalize_actions(torch.from_numpy(ep["action"][steps].reshape(len(starts), h + 4, k, 2)))
            zw = z[frames]
            out = model.rollout(zw[:, :h], a[:, : h - 1], a[:, h - 1:])
            pred5.append(probe(out[:, 4, : model.visual_dim]).numpy())
            truth5.append(ep["state"][frames[:, -1]])
    frozen_err = pose_errors(env, np.concatenate(frozen), np.concatenate(truth))
    pred_err = pose_errors(env, np.concatenate(pred5), np.concatenate(truth5))
    figures = manifest["wm_eval"]
    for name, errors in frozen_err.items():
        stated = figures["frozen_probe"][name]["median"]
        assert np.median(errors) <= 1.5 * stated + 1.0, (name, np.median(errors), stated)
    for name, errors in pred_err.items():
        stated = figures["rollout"]["5"]["probe_on_prediction"][name]["median"]
        assert np.median(errors) <= 1.5 * stated + 2.0, (name, np.median(errors), stated)


@pytest.mark.parametrize("name", SHIPPED_IDMS)
def test_shipped_inverse_dynamics_model_matches_its_manifest(name):
    """UniPi's shipped IDMs: on fresh expert episodes their action chunks are as accurate as their manifests'
    validation figures say, and far better than predicting the mean action."""
    from gvpwm_ros.planning.inverse_dynamics import load_idm

    torch.set_num_threads(1)
    env = name.split("_")[0]
    manifest = json.loads((CKPT / f"{name}.json").read_text())
    path = CKPT / manifest["checkpoint"]
    assert path.stat().st_size <= 20 * 1024 * 1024
    model = load_idm(path)
    k = model.cfg.frameskip
    errors, baseline = [], []
    with torch.no_grad():
        for ep in fresh_expert_frames(env):
            starts = np.arange(0, len(ep["obs"]) - k - 1, 3)
            target = model.normalize_actions(torch.from_numpy(ep["action"][starts[:, None] + np.arange(k)]))
            pred = model(torch.from_numpy(ep["obs"][starts]), torch.from_numpy(ep["obs"][starts + k]))
            errors.append(((pred - target) ** 2).mean(-1).numpy())
            baseline.append((target ** 2).mean(-1).numpy())
    mse, zero = float(np.concatenate(errors).mean()), float(np.concatenate(baseline).mean())
    assert mse <= 1.5 * manifest["training"]["val_loss"] + 0.05, (mse, manifest["training"]["val_loss"])
    assert mse <= 0.5 * zero, (mse, zero)


@pytest.mark.parametrize("name", SHIPPED_GENERATORS)
def test_shipped_video_generator_matches_its_manifest_and_draws_the_scene(name):
    """Each shipped generator: its manifest's file, size and training (D_demo: 100 expert episodes of the train
    split), and on three validation tasks plans that keep o_0 and o_g exactly and whose in-between frames show the
    scene, not noise (within 25 grey levels of the nearer end on average; a sampler or model that left the noise in,
    as the v-prediction model did, is near 100)."""
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.video.generator.checkpoint import load_generator
    from gvpwm_ros.video.quality import assess
    from gvpwm_ros.video.sources import make_video_plan

    torch.set_num_threads(1)
    env = name.split("_")[0]
    manifest = json.loads((CKPT / f"{name}.json").read_text())
    path = CKPT / manifest["checkpoint"]
    assert manifest["checkpoint"] == f"{name}.pt" and path.stat().st_size <= 20 * 1024 * 1024
    assert hashlib.sha256(path.read_bytes()).hexdigest() == manifest["sha256"]
    assert manifest["training"]["finished"] and manifest["data"]["train"]["collect"]["split"] == "train"
    assert manifest["data"]["train"]["expert_episodes"] == 100
    assert load_generator(path).cfg.env == env
    for task in load_taskset(env, 25, verify=0, split="val")[0][:3]:
        frames = make_video_plan(task, "generated", 64, task.frameskip, seed=0).frames
        start, goal = task.make_env(64).observe()["pixels"], task.goal_image(64)
        quality = assess(frames, start, goal, env)
        assert quality.start_error == 0.0 and quality.goal_error == 0.0
        middle = frames[1:-1].astype(np.int16)
        nearer = np.minimum(np.abs(middle - start.astype(np.int16)).mean((1, 2, 3)),
                            np.abs(middle - goal.astype(np.int16)).mean((1, 2, 3)))
        assert nearer.mean() < 25, (task.task_id, nearer.round(1))


@pytest.mark.parametrize("name", SHIPPED_CAMERA_MODELS)
def test_shipped_camera_model_reads_other_looks_as_the_own_one(name):
    """The appearance-adapted model encodes fresh frames drawn in the validation looks and a held-out one about where
    the shipped model encodes them in its own look (its manifest's figures), and keeps the own look, where the
    shipped model alone does not read the other looks."""
    from gvpwm_ros.envs.pusht import render_pusht
    from gvpwm_ros.envs.pusht_looks import LOOKS

    torch.set_num_threads(1)
    manifest = json.loads((CKPT / f"{name}.json").read_text())
    path = CKPT / manifest["checkpoint"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == manifest["sha256"] and path.stat().st_size <= 20 * 2**20
    adapted, _ = load_checkpoint(path)
    own, _ = load_checkpoint(CKPT / "pusht_wm.pt")
    assert adapted.cfg.appearance_adapter > 0
    states = np.concatenate([ep["state"][::3] for ep in fresh_expert_frames("pusht", episodes=2, steps=120)])
    own_frames = np.stack([render_pusht(s, 64) for s in states])
    with torch.no_grad():
        target = own.encode_visual(torch.from_numpy(own_frames))

        def error(model, look):
            frames = np.stack([render_pusht(s, 64, look=LOOKS[look], goal_region=states[-1, 2:5]) for s in states])
            return float((model.encode_visual(torch.from_numpy(frames)) - target).pow(2).mean())

        assert error(adapted, "default") < 5e-4  # measured 4e-5 on the validation episodes
        assert error(adapted, "studio") < 2e-3  # 2e-4
        assert error(adapted, "workshop") < 3e-2  # 6e-3: a filled goal region, still read worst
        assert error(adapted, "night") < 1e-2
        assert error(own, "studio") > 1e-2  # 0.016: what the adapter is for
