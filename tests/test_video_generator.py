"""The first-last-frame video generator (gvpwm_ros/video/generator): training, resume, generation, the `generated`
source, `gvpwm video train|generate`, video_node's generated plans. Tiny models built from configs, seeded."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from gvpwm_ros.data.collect import CollectConfig, collect
from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.video.generator import checkpoint
from gvpwm_ros.video.generator.checkpoint import load_generator, save_generator
from gvpwm_ros.video.generator.clips import Clips
from gvpwm_ros.video.generator.config import VideoGenConfig
from gvpwm_ros.video.generator.demos import load_demos
from gvpwm_ros.video.generator.files import noise_seed
from gvpwm_ros.video.generator.model import FirstLastFrameUNet
from gvpwm_ros.video.generator.pipeline import FirstLastFramePipeline, align_to_steps
from gvpwm_ros.video.generator.plan import generate_frames, render_state
from gvpwm_ros.video.generator.schedulers import noise_scheduler
from gvpwm_ros.video.generator.train import VideoTrainConfig, diffusion_loss, train
from gvpwm_ros.video.io import load_video_plan
from gvpwm_ros.video.sources import make_video_plan

TINY = {"frames": 6, "channels": [8, 8, 16], "attention": [False, False, True]}
"""A 55k-parameter generator: 6 frames (4 generated), three UNet levels, attention at the lowest (16 x 16)."""


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: beside another job on 2 cores, two threads make these tiny convolutions 10x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_run(data: Path, out: Path, **changes) -> VideoTrainConfig:
    settings = dict(data=str(data), out=str(out), steps=6, batch_size=2, horizons=(2, 12), val_clips=4, val_every=3,
                    checkpoint_every=2, warmup_steps=2, threads=1, model=TINY)
    return VideoTrainConfig(**{**settings, **changes})


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory) -> Path:
    """4 Push-T expert episodes of 60 steps (what `gvpwm data collect --expert-fraction 1` writes)."""
    out = tmp_path_factory.mktemp("demo") / "pusht_demo"
    collect(CollectConfig(env="pusht", episodes=4, steps=60, expert_fraction=1.0, workers=1), out, progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory) -> str:
    """A tiny Push-T generator with seeded random weights."""
    torch.manual_seed(0)
    return str(save_generator(FirstLastFrameUNet(VideoGenConfig(**TINY)), tmp_path_factory.mktemp("vg") / "vg.pt"))


@pytest.fixture(scope="module")
def task():
    return load_taskset("pusht", 25, verify=0)[0][0]


def test_default_model_fits_the_shipping_limit():
    model = FirstLastFrameUNet(VideoGenConfig())
    assert 4e6 < model.num_parameters() * 4 <= checkpoint.MAX_BYTES, model.num_parameters()


def test_residual_generator_predicts_the_change_from_the_start():
    """With residual, a UNet that outputs nothing gives o_0 in every in-between frame; other targets are refused."""
    torch.manual_seed(0)
    model = FirstLastFrameUNet(VideoGenConfig(**TINY, residual=True))
    for p in model.unet.conv_out.parameters():
        torch.nn.init.zeros_(p)
    start, goal = torch.rand(2, 3, 64, 64) * 2 - 1, torch.rand(2, 3, 64, 64) * 2 - 1
    out = model(torch.randn(2, 4, 3, 64, 64), torch.tensor([10, 900]), start, goal, torch.tensor([125.0, 250.0]))
    assert torch.equal(out, start.unsqueeze(1).expand_as(out))
    with pytest.raises(ValueError, match="residual needs prediction_type 'sample'"):
        VideoGenConfig(**TINY, residual=True, prediction_type="v_prediction")


def test_clips_span_their_horizon_inside_one_episode(demo_dir):
    data = load_demos(str(demo_dir), "pusht")
    clips = Clips(data, frames=6, frameskip=5, horizons=(2, 12))
    index, span = clips.draw(np.random.default_rng(0), 200)
    assert index.shape == (200, 6) and set(np.unique(span)) <= set(range(10, 61, 5))
    assert np.array_equal(index[:, -1] - index[:, 0], span)  # first frame o_0, last o_g, T x frameskip apart
    episode = data.episode_of(index)
    assert (episode == episode[:, :1]).all()
    with pytest.raises(ValueError, match="no episode holds a horizon of 13"):
        Clips(data, frames=6, frameskip=5, horizons=(13, 20))


def test_training_steps_lower_the_loss_on_a_tiny_batch(demo_dir):
    data = load_demos(str(demo_dir), "pusht")
    frames, span = Clips(data, 6, 5, (2, 12)).batch(np.random.default_rng(0), 4)
    frames, span = torch.from_numpy(frames), torch.from_numpy(span)
    torch.manual_seed(0)
    cfg = VideoGenConfig(**TINY)
    model, scheduler = FirstLastFrameUNet(cfg), noise_scheduler(cfg)
    g = torch.Generator().manual_seed(0)
    noise, t = torch.randn(4, cfg.generated, 3, 64, 64, generator=g), torch.randint(0, 1000, (4,), generator=g)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(15):
        loss = diffusion_loss(model, scheduler, frames, span, noise=noise, timesteps=t)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.7 * losses[0], losses


def test_resume_continues_bit_for_bit(demo_dir, tmp_path):
    whole = train(tiny_run(demo_dir, tmp_path / "whole"), progress=False)
    cfg = tiny_run(demo_dir, tmp_path / "parts")
    train(cfg, progress=False, stop_after=3)  # interrupted after step 3 (a save at step 2, one at the stop)
    state = torch.load(tmp_path / "parts" / "state.pt", weights_only=True)
    assert state["step"] == 3 and not json.loads((tmp_path / "parts" / "manifest.json").read_text())["training"][
        "finished"]
    parts = train(cfg, progress=False)  # the same command again: continues from step 3
    a, b = torch.load(whole, weights_only=True), torch.load(parts, weights_only=True)
    assert a["state_dict"].keys() == b["state_dict"].keys()
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert a["train"]["val_loss"] == b["train"]["val_loss"] and b["train"]["resumes"] == 1
    sa = torch.load(tmp_path / "whole" / "state.pt", weights_only=True)
    sb = torch.load(tmp_path / "parts" / "state.pt", weights_only=True)
    assert all(torch.equal(sa["model"][k], sb["model"][k]) for k in sa["model"])
    assert sa["logs"] == sb["logs"]
    with pytest.raises(ValueError, match="other settings"):
        train(replace(cfg, batch_size=3), progress=False)
    manifest = json.loads((tmp_path / "parts" / "manifest.json").read_text())
    assert manifest["training"]["finished"] and manifest["training"]["steps"] == 6
    assert manifest["commands"][0].startswith("gvpwm data collect --env pusht --split train --episodes 4 --steps 60")
    assert manifest["commands"][-1].startswith("gvpwm video train --env pusht")
    assert manifest["size_bytes"] == parts.stat().st_size and manifest["data"]["train"]["expert_episodes"] == 3


def test_a_gpu_asked_for_without_one_is_a_clear_error(demo_dir, tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this host has a GPU: the error is for hosts without one")
    with pytest.raises(ValueError, match="sees no GPU"):
        train(tiny_run(demo_dir, tmp_path / "gpu", device="cuda"), progress=False)


def test_generation_keeps_the_ends_and_is_deterministic_for_a_seed(tiny_ckpt, task):
    model = load_generator(tiny_ckpt)
    start = task.make_env(64).observe()["pixels"]
    goal = task.goal_image(64)
    pipe = FirstLastFramePipeline(model)
    a = pipe(start, goal, horizon=25, frameskip=5, seed=3, steps=4)
    assert a.shape == (6, 64, 64, 3) and a.dtype == np.uint8
    assert np.array_equal(a[0], start) and np.array_equal(a[-1], goal)
    assert np.array_equal(a, pipe(start, goal, 25, 5, seed=3, steps=4))
    assert not np.array_equal(a[1:-1], pipe(start, goal, 25, 5, seed=4, steps=4)[1:-1])
    model_steps, env_steps = align_to_steps(a, 25, 5, 5), align_to_steps(a, 25, 5, 1)
    assert model_steps.shape == (26, 64, 64, 3) and env_steps.shape == (126, 64, 64, 3)
    for frames in (model_steps, env_steps):
        assert np.array_equal(frames[0], start) and np.array_equal(frames[-1], goal)
    with pytest.raises(ValueError, match="generator's resolution"):
        pipe(start[:32, :32], goal, 25)


def test_float16_storage_halves_the_file_and_plans_within_a_grey_level(tiny_ckpt, task, tmp_path):
    from gvpwm_ros.video.generator.checkpoint import generator_train_info

    half = save_generator(load_generator(tiny_ckpt), tmp_path / "half.pt", train={"steps": 7}, half=True)
    assert half.stat().st_size < 0.7 * Path(tiny_ckpt).stat().st_size  # the keys weigh in a tiny model
    assert generator_train_info(half) == {"steps": 7}
    model = load_generator(half)
    assert all(p.dtype == torch.float32 for p in model.parameters())
    start, goal = task.make_env(64).observe()["pixels"], task.goal_image(64)
    a = FirstLastFramePipeline(load_generator(tiny_ckpt))(start, goal, 25, 5, seed=3, steps=4).astype(int)
    b = FirstLastFramePipeline(model)(start, goal, 25, 5, seed=3, steps=4).astype(int)
    assert np.abs(a - b).mean() < 1.0, np.abs(a - b).mean()


def test_generated_source_uses_the_start_and_the_goal_only(tiny_ckpt, task):
    plan = make_video_plan(task, "generated", 64, 5, seed=2, generator=tiny_ckpt)
    assert plan.frames.shape == (26, 64, 64, 3) and plan.raw_frames.shape == (126, 64, 64, 3)
    assert np.array_equal(plan.frames[0], task.make_env(64).observe()["pixels"])
    assert np.array_equal(plan.frames[-1], task.goal_image(64))
    other_segment = replace(task, actions=np.zeros_like(task.actions))  # same start and goal, no expert segment
    assert np.array_equal(make_video_plan(other_segment, "generated", 64, 5, seed=2, generator=tiny_ckpt).frames,
                          plan.frames)
    assert not np.array_equal(make_video_plan(task, "generated", 64, 5, seed=3, generator=tiny_ckpt).frames,
                              plan.frames)
    with pytest.raises(ValueError, match="takes no generator"):
        make_video_plan(task, "oracle", 64, 5, generator=tiny_ckpt)


def test_a_missing_generator_names_the_command_that_trains_one(task, tmp_path, monkeypatch):
    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", tmp_path)  # no shipped generator there
    with pytest.raises(FileNotFoundError, match=r"pusht_videogen\.pt not found: train one with `gvpwm video train "
                                                r"--env pusht"):
        make_video_plan(task, "generated", 64, 5)
    with pytest.raises(FileNotFoundError, match="nope.pt not found"):
        make_video_plan(task, "generated", 64, 5, generator=str(tmp_path / "nope.pt"))


def test_run_episode_follows_a_generated_plan(tiny_ckpt, task):
    from gvpwm_ros.eval.episode import make_problem, run_episode
    from gvpwm_ros.planning.factory import make_planner

    problem = make_problem(task, "generated", 64, seed=1, generator=tiny_ckpt)
    assert np.array_equal(problem.video_plan, make_video_plan(task, "generated", 64, 5, seed=1,
                                                              generator=tiny_ckpt).frames)
    record = run_episode(task, make_planner("unipi", "pusht", 25), "generated", seed=1, generator=tiny_ckpt)
    assert record["source"] == "generated" and len(record["actions"]) == 25 * 5


def test_cli_trains_and_pregenerates_end_to_end(demo_dir, tiny_ckpt, tmp_path, task):
    from gvpwm_ros import cli

    run = tmp_path / "run"
    argv = ["video", "train", "--env", "pusht", "--data", str(demo_dir), "--out", str(run), "--steps", "2",
            "--batch-size", "2", "--threads", "1", "--model", json.dumps(TINY)]
    assert cli.main(argv) == 0
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["training"]["steps"] == 2 and manifest["training"]["val_loss"] is not None
    assert manifest["commands"][-1] == (f"gvpwm video train --env pusht --data {demo_dir} --out {run} --steps 2 "
                                        f"--batch-size 2 --model '{json.dumps(TINY)}'")
    before = (run / "model.pt").read_bytes()
    assert cli.main(argv) == 0 and (run / "model.pt").read_bytes() == before  # finished: a re-run changes nothing
    assert cli.main(["video", "train", "--env", "wall", "--data", str(demo_dir), "--out", str(tmp_path / "w"),
                     "--threads", "1"]) == 2  # Push-T data

    out = tmp_path / "plans"
    argv = ["video", "generate", "--env", "pusht", "--horizon", "25", "--split", "val", "--seed", "1", "--out",
            str(out), "--generator", tiny_ckpt, "--n", "2", "--sampling-steps", "3", "--threads", "1"]
    assert cli.main(argv) == 0
    index = json.loads((out / "index.json").read_text())
    assert len(index["files"]) == 2 and index["frames"] == 6 and index["settings"]["seed"] == 1
    file = out / index["files"][task.task_id]
    start, goal = task.make_env(64).observe()["pixels"], task.goal_image(64)
    expected = generate_frames(start, goal, 25, 5, "pusht", tiny_ckpt, noise_seed(1), steps=3)
    assert np.array_equal(np.load(file)["frames"], expected)
    plan = load_video_plan(file, horizon=25)  # what --source file and video_node's video_file read
    assert plan.frames.shape == (26, 64, 64, 3) and np.array_equal(plan.frames[-1], goal)
    assert cli.main(argv) == 0 and np.array_equal(np.load(file)["frames"], expected)  # resumed: kept
    assert cli.main([*argv[:-4], "--sampling-steps", "4", "--threads", "1"]) == 2  # other settings, same folder


def test_pregenerated_file_and_generated_source_make_the_same_plan(tiny_ckpt, task, tmp_path):
    from gvpwm_ros.video.generator.pregenerate import pregenerate

    pregenerate("pusht", 25, tmp_path, seed=5, generator=tiny_ckpt, n=1, progress=False)
    from_file = load_video_plan(tmp_path / f"{task.task_id}.npz", horizon=25).frames
    online = make_video_plan(task, "generated", 64, 5, seed=5, generator=tiny_ckpt).frames
    assert np.abs(from_file.astype(int) - online.astype(int)).max() <= 1  # the same frames, aligned in one or two


def _video_node(module_name: str, ros_env, monkeypatch):
    """video_node/video_node.py imported as a module, and an rclpy context on the test's own domain."""
    import importlib.util

    import rclpy

    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    path = Path(__file__).resolve().parents[1] / "video_node" / "video_node.py"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    return module, context


def test_video_node_generates_from_the_task_message_alone(tiny_ckpt, task, ros_env, monkeypatch, tmp_path):
    """A Task id that is in no task set (a simulator's own task): the plan comes from the start state rendered and
    the goal image; with start_image start_state a Task without a start state is rejected. A folder of
    pre-generated plans serves as video_file."""
    from gvpwm_ros.video.generator.pregenerate import pregenerate

    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter

    from gvpwm_ros.ros import convert

    module, context = _video_node("_video_node_under_test", ros_env, monkeypatch)
    node = module.VideoNode(context=context, parameter_overrides=[
        Parameter("source", value="generated"), Parameter("generator", value=tiny_ckpt), Parameter("seed", value=4),
        Parameter("start_image", value="start_state")])
    try:
        goal = task.goal_image(64)
        own = convert.TaskData("my_sim_task_7", "pusht", 25, 5, goal, task.start_state)
        frames, stride, source = node.make_plan(own)
        assert (stride, source) == (5, "generated") and frames.shape == (26, 64, 64, 3)
        assert np.array_equal(frames[0], task.make_env(64).observe()["pixels"]) and np.array_equal(frames[-1], goal)
        online = make_video_plan(task, "generated", 64, 5, seed=4, generator=tiny_ckpt).frames
        assert np.abs(frames.astype(int) - online.astype(int)).max() <= 1
        node.on_task(convert.task_to_msg(convert.TaskData("no_start", "pusht", 25, 5, goal), Time(sec=1)))
        assert node.rejections.count == 1 and "start_state" in node.rejections.last
        pregenerate("pusht", 25, tmp_path, seed=4, generator=tiny_ckpt, n=1, progress=False)
        files = module.VideoNode(context=context, parameter_overrides=[
            Parameter("source", value="file"), Parameter("video_file", value=str(tmp_path))])
        try:
            frames, stride, _ = files.make_plan(convert.TaskData(task.task_id, "pusht", 25, 5, goal))
            assert stride == 5 and np.array_equal(frames, load_video_plan(tmp_path / f"{task.task_id}.npz", 25).frames)
            with pytest.raises(FileNotFoundError, match="holds no plan for task 'my_sim_task_7'"):
                files.make_plan(own)
        finally:
            files.destroy_node()
    finally:
        node.destroy_node()
        context.try_shutdown()


def test_video_node_generates_from_the_first_observation(tiny_ckpt, task, ros_env, monkeypatch):
    """A Task without a start state (a camera's task): the plan waits for the task's first observation (image and
    proprio paired by stamp), starts from exactly that image, and is published once. An observation that came
    before its Task is used; one stamped before the Task (an earlier episode's) is not; a wrong-size image is a
    counted rejection."""
    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter

    from gvpwm_ros.ros import convert, diagnostics

    module, context = _video_node("_video_node_first_observation", ros_env, monkeypatch)
    node = module.VideoNode(context=context, parameter_overrides=[
        Parameter("source", value="generated"), Parameter("generator", value=tiny_ckpt), Parameter("seed", value=4)])
    published = []
    node.plan_pub.publish = published.append  # what would go out on video_plan
    goal = task.goal_image(64)
    camera = task.make_env(64).observe()["pixels"].copy()
    camera[:6] = 40  # not what the project's renderer would draw from any state: a camera's own frame

    def observe(task_id: str, sec: int, pixels: np.ndarray = camera) -> None:
        node.on_image(convert.image_to_msg(pixels, Time(sec=sec)))
        node.on_proprio(convert.proprio_to_msg(np.zeros(4), task_id, 0, Time(sec=sec)))

    def issue(task_id: str, sec: int) -> None:
        node.on_task(convert.task_to_msg(convert.TaskData(task_id, "pusht", 25, 5, goal), Time(sec=sec)))

    try:
        issue("camera_task", 10)
        assert not published and node.rejections.count == 0
        report = node.report()
        assert report.level == diagnostics.WARN and "first observation of task camera_task" in report.message
        observe("someone_else", 11)  # another task's observation: still waiting
        node.on_image(convert.image_to_msg(np.zeros((32, 32, 3), np.uint8), Time(sec=11)))
        assert not published and node.rejections.count == 1 and "64x64" in node.rejections.last
        observe("camera_task", 12)
        assert len(published) == 1 and node.served and node.pending is None
        frames, stride, source, task_id = convert.msg_to_video_plan(published[0], expected_size=64)
        assert (task_id, stride, source, len(frames)) == ("camera_task", 5, "generated", 26)
        assert np.array_equal(frames[0], camera) and np.array_equal(frames[-1], goal)
        observe("camera_task", 13)  # later observations of the same episode: no second plan
        assert len(published) == 1
        issue("camera_task", 14)  # the same task again, a new episode: its own first observation, not step 13's
        assert len(published) == 1 and node.pending is not None
        observe("early", 21)  # an observation before its Task: used when the Task comes
        issue("early", 20)
        assert len(published) == 2 and convert.msg_to_video_plan(published[1])[3] == "early"

        rng = np.random.default_rng(0)  # hostile observations while a task waits: bounded, counted, no plan
        issue("waiting", 100)
        rejected = node.rejections.count
        for i in range(300):
            stamp = Time(sec=int(rng.integers(0, 2 ** 31)), nanosec=int(rng.integers(0, 10 ** 9)))
            side = int(rng.choice([64, 63, 1]))
            node.on_image(convert.image_to_msg(rng.integers(0, 256, (side, side, 3), dtype=np.uint8), stamp))
            task_id = "x" * int(rng.choice([3, 5000])) if i % 3 else "waiting"
            node.on_proprio(convert.proprio_to_msg(np.zeros(4), task_id, 0, Time(sec=stamp.sec - 200)))
        assert len(node.pairs.halves) <= 8 and len(node.firsts.recent) <= 8
        assert node.rejections.count > rejected and len(published) == 2 and node.pending is not None
        observe("waiting", 101)
        assert len(published) == 3 and np.array_equal(convert.msg_to_video_plan(published[2])[0][0], camera)
    finally:
        node.destroy_node()
        context.try_shutdown()


def test_render_state_is_the_first_observation():
    for env, horizon in (("pusht", 25), ("wall", 25)):
        t = load_taskset(env, horizon, verify=0)[0][1]
        layout = t.layout if env == "wall" else None
        assert np.array_equal(render_state(env, t.start_state, 64, layout), t.make_env(64).observe()["pixels"])

