"""Plan-quality detectors (gvpwm_ros/video/quality.py): quiet on the expert's plans, firing on the corruptions made
to break each rule, exact on hand-drawn frames; `gvpwm video quality` writes the table the report shows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.envs.pusht import render_pusht
from gvpwm_ros.video.quality import DETECTORS, assess, score_sources
from gvpwm_ros.video.sources import make_video_plan


def _assess(task, source: str):
    frames = make_video_plan(task, source, 64, task.frameskip).frames
    return assess(frames, task.make_env(64).observe()["pixels"], task.goal_image(64), task.env)


@pytest.mark.parametrize("env", ["pusht", "wall"])
def test_the_oracle_is_quiet_and_keeps_its_ends(env):
    for task in load_taskset(env, 25, verify=0, split="val")[0][:8]:
        q = _assess(task, "oracle")
        assert q.start_error == 0.0 and q.goal_error == 0.0
        assert not any(q.flags().values()), (task.task_id, q)


@pytest.mark.parametrize("env, source, detector", [("pusht", "bilocation", "bilocation"), ("pusht", "morph", "morph"),
                                                   ("wall", "teleport", "teleport"),
                                                   ("wall", "rigid_violation", "rigid")])
def test_each_corruption_fires_its_detector(env, source, detector):
    tasks = load_taskset(env, 25, verify=0, split="val")[0][:6]
    fired = [_assess(t, source).flags()[detector] for t in tasks]
    assert sum(fired) >= 4, fired


def test_hand_drawn_frames():
    state = np.array([100.0, 100.0, 300.0, 300.0, 0.3, 0.0, 0.0])
    frame = render_pusht(state, 64)
    still = np.stack([frame] * 3)
    assert not any(assess(still, frame, frame, "pusht").flags().values())
    ghost = frame.copy()
    ghost[50:53, 10:13] = (65, 105, 225)  # a second agent
    q = assess(np.stack([frame, ghost, frame]), frame, frame, "pusht")
    assert q.bilocation == 1 and q.agent_missing == 0
    far = render_pusht(np.array([450.0, 100.0, 300.0, 300.0, 0.3, 0.0, 0.0]), 64)  # 44 px in one step
    assert assess(np.stack([frame, far]), frame, far, "pusht").teleport == 1
    pushed = render_pusht(np.array([100.0, 100.0, 330.0, 300.0, 0.3, 0.0, 0.0]), 64)  # the block moves untouched
    assert assess(np.stack([frame, pushed]), frame, pushed, "pusht").rigid == 1
    assert assess(np.stack([frame, frame]), frame, pushed, "pusht").goal_error > 0
    with pytest.raises(ValueError, match="must be"):
        assess(frame[None], frame, frame, "pusht")


def test_cli_writes_the_table_and_the_report_shows_it(tmp_path, capsys):
    from gvpwm_ros import cli
    from gvpwm_ros.eval.report import render_quality

    argv = ["video", "quality", "--env", "wall", "--horizon", "25", "--sources", "oracle,teleport", "--n", "3",
            "--out", str(tmp_path), "--threads", "1"]
    assert cli.main(argv) == 0
    table = json.loads((tmp_path / "val" / "video_quality.json").read_text())
    rows = table["wall_T25"]["sources"]
    assert rows["oracle"]["plans"] == 3 and rows["teleport"]["teleport_plans"] == 1.0
    assert rows["oracle"] == {**score_sources("wall", 25, ["oracle"], n=3, progress=False)["oracle"]}
    text = render_quality(tmp_path / "val")
    assert "## Plan quality" in text and "| Wall T=25 | teleport | 3 | 0.0 | 0.0 |" in text
    assert all(d in text for d in DETECTORS)
    assert cli.main([*argv[:7], "nope", *argv[8:]]) == 2  # an unknown source is a clear error
