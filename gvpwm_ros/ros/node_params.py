"""The parameters of sim_node, video_node, planner_node and the recorder (see gvpwm_ros.ros.params).

Free of ROS imports: the launcher validates configurations against these tables before it starts a process.
"""

from __future__ import annotations

from gvpwm_ros.ros.params import Param

SIM_NODE = (
    Param("env", "pusht", "simulator: pusht or wall"),
    Param("mode", "lockstep", "lockstep: one model step per action command for the latest observation "
          "(deterministic); realtime: physics at its own rate, the latest command held"),
    Param("resolution", 64, "side of the square rgb8 observation and goal images, pixels"),
    Param("horizon", 25, "T, model steps per episode; selects the task set <env>_T<horizon>"),
    Param("taskset_dir", "", "folder of task set files <env>_T<horizon>.npz; empty: the shipped sets"),
    Param("split", "val", "shipped task set split: val (for trying things) or test (for reporting)"),
    Param("task_index", 0, "index of the first task in the task set (the next episodes take the following ones)"),
    Param("seed", -1, "-1: tasks from the task set; >= 0: a task made from this seed (expert segment), "
          "the next episodes from seed + 1, ..."),
    Param("episodes", 1, "episodes to run; 0: no limit"),
    Param("auto_reset", True, "start the next task as soon as an episode ends; false: wait for a message on reset"),
    Param("exit_when_done", False, "exit (code 0) after the last episode; the launcher then stops the graph"),
    Param("republish_s", 1.0, "lockstep: re-send the latest observation when no command answered it for this "
          "long, seconds (a planner that started or restarted late still gets it)"),
    Param("step_period_s", 0.0, "lockstep: minimum wall time between two observations, seconds (0: as fast "
          "as the planner answers); for watching an episode, or to slow it down in tests"),
    Param("wait_for_subscribers", 1, "start the first episode only once observation has this many subscribers "
          "(a planner; gvpwm launch counts the planner and the recorder it starts unless this is set)"),
    Param("start_delay_s", 0.5, "seconds to wait before the first episode, after the subscribers are there: "
          "lets them match the other topics too"),
    Param("look", "default", "how the camera draws Push-T (gvpwm_ros/envs/pusht_looks.py): default (the renderer "
          "the world models were trained on), or studio, workshop, lab, night: other cameras' looks, same physics and "
          "tasks"),
    Param("real_time_factor", 1.0, "realtime: simulated seconds per wall-clock second"),
    Param("stale_steps", 1, "realtime: a command answering an observation more than this many model steps old "
          "is stale: dropped and counted"),
)

VIDEO_NODE = (
    Param("source", "oracle", "video plan source: a name of gvpwm_ros.video.SOURCES (oracle, mb3, mb5, mb10, "
          "teleport, bilocation, morph, rigid_violation, generated) or file"),
    Param("severity", -1.0, "corruption severity in [0, 1] for the synthetic sources; -1: the source's default"),
    Param("seed", 0, "seed of the source's random choices (generated: of its noise)"),
    Param("video_file", "", "source file: a video (.mp4, ...), .npz/.npy frames or a folder of PNGs, spanning "
          "the task from start to goal; or a folder written by gvpwm video generate (index.json), whose file for "
          "the task's id is used"),
    Param("generator", "", "source generated: the video generator checkpoint (.pt); empty: the shipped "
          "gvpwm_ros/checkpoints/<env>_videogen.pt"),
    Param("start_image", "auto", "source generated: where the plan's first frame o_0 comes from: observation (the "
          "task's first image on observation, paired by stamp with a proprio naming the task: any simulator or "
          "camera), start_state (the Task's start_state rendered through this project's env, in look) or auto "
          "(start_state if the Task has one, else observation)"),
    Param("resolution", 64, "side of the published frames, pixels (the observation size)"),
    Param("look", "default", "the camera look the replayed sources (oracle, mb3, mb5, mb10) and the generated "
          "source's rendered start image (start_image start_state) are drawn in: sim_node's look"),
    Param("taskset_dir", "", "folder of task set files to find tasks in; empty: the shipped sets"),
    Param("split", "val", "shipped task set split to find tasks in (val or test); a task in neither is re-made "
          "from the seed in its id"),
    Param("max_horizon", 1000, "largest task horizon T served, model steps; a Task beyond it (or with frameskip "
          "beyond 50) is rejected before any work (re-making a seed task of T = 1000 takes about 10 s)"),
)

PLANNER_NODE = (
    Param("method", "gvpwm", "planner: gvpwm, mpc_cem, mpc_gd or unipi"),
    Param("world_model", "", "world-model checkpoint (.pt) or a shipped one's name (pusht_wm_anylook: Push-T "
          "through another camera, docs/models.md); empty: the shipped gvpwm_ros/checkpoints/<env>_wm.pt"),
    Param("idm", "", "inverse-dynamics checkpoint for unipi; empty: the shipped <env>_idm.pt"),
    Param("preset", "tuned", "GVP-WM configuration the ablation and overrides start from: tuned "
          "(gvpwm_ros.planning.config.tuned_config, for the shipped world models) or paper (Appendix C)"),
    Param("ablation", "", "GVP-WM ablation (a key of gvpwm_ros.planning.config.ABLATIONS); empty: none"),
    Param("planner_overrides", "{}", "planner config fields to change, as a JSON object, e.g. "
          "{\"I_alm\": 10, \"C\": 100}; unknown names are an error"),
    Param("resolution", 64, "expected side of the observation images, pixels; other sizes are rejected"),
    Param("torch_threads", 1, "torch intra-op threads for the solves (0: torch's default). 1 is fastest on "
          "a loaded 2-core machine"),
    Param("wait_for_subscribers", 0, "answer observations only once action has this many subscribers and "
          "planner_status one fewer (gvpwm launch sets sim_node + recorder), so a bag holds every command; "
          "lockstep sim_node re-sends unanswered observations"),
    Param("publish_imagined", False, "publish the decoded imagined frames of each GVP-WM solve on imagined"),
    Param("prepare", "", "build the planner for this env:horizon (e.g. pusht:25) before subscribing to "
          "observations, so that its compile (the default tuned preset compiles; preset paper does not unless "
          "planner_overrides sets {\"compile\": true}) is done before sim_node, which waits for this "
          "subscription, starts; empty: build it at the first task"),
    Param("max_horizon", 1000, "largest task horizon T planned for, model steps; a Task beyond it (or with frameskip "
          "beyond 50) is rejected before any allocation"),
    Param("realtime", False, "sim_node runs in real time: a solve longer than the model step (frameskip / 10 s) is "
          "a WARN on /diagnostics; gvpwm launch sets it from sim_node's mode"),
    Param("max_proprio_abs", 10000.0, "largest absolute proprioceptive value accepted, env units (Push-T positions "
          "are 0..512, velocities within +-5000); a Proprioception beyond it, non-finite or not of the env's "
          "dimension (Push-T 4, Wall 2) is rejected"),
)

RECORDER = (
    Param("bag", "", "output bag folder (must not exist); empty: bags/<date>-<time>"),
    Param("topics", "", "comma-separated topics to record; empty: every topic of the graph (gvpwm_ros.ros.graph)"),
    Param("discover_s", 0.5, "how often to look for further topics in the node's namespace, seconds (0: never)"),
    Param("depth", 1000, "history depth (KEEP_LAST) of each subscription, messages: what the middleware holds for "
          "the recorder while it writes (the topic's reliability and durability are kept); a burst beyond it is "
          "lost, counted per publisher and reported"),
)

NODES = {"sim_node": SIM_NODE, "video_node": VIDEO_NODE, "planner_node": PLANNER_NODE, "recorder": RECORDER}


def main(argv: list[str] | None = None) -> int:
    """Rewrite the parameter tables of docs/interfaces.md from these tables (--check: only say if they differ).

        python -m gvpwm_ros.ros.node_params docs/interfaces.md [--check]
    """
    import argparse
    from pathlib import Path

    from gvpwm_ros.ros.params import doc_tables

    parser = argparse.ArgumentParser(prog="python -m gvpwm_ros.ros.node_params", description=main.__doc__)
    parser.add_argument("doc", type=Path, help="the Markdown file with a '## Parameters' section (docs/interfaces.md)")
    parser.add_argument("--check", action="store_true", help="exit 1 if the tables differ, write nothing")
    args = parser.parse_args(argv)
    text = args.doc.read_text()
    generated = doc_tables(text, NODES)
    if generated == text:
        print(f"{args.doc}: parameter tables up to date")
        return 0
    if args.check:
        print(f"{args.doc}: parameter tables differ from gvpwm_ros/ros/node_params.py")
        return 1
    args.doc.write_text(generated)
    print(f"{args.doc}: parameter tables rewritten")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
