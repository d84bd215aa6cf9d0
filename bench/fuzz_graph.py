"""A longer fuzz of the node graph: messages sent, rejections, crashes and peak memory per node.

The seeded hostile messages of gvpwm_ros.ros.fuzz (the same as tests/test_ros_fuzz.py's, which sends 3,000) on
every input topic of a running graph (sim_node, video_node, planner_node as processes, a one-task Push-T T = 3 set
and a small random world model: gvpwm_ros.ros.harness), at a fixed pace; then a normal lockstep episode. Per node:
what it was sent that it must refuse, what it counted as rejected, whether it crashed (exit code during the fuzz),
its resident memory before the fuzz and its peak (VmHWM, start-up included) and the growth, and its exit code on
SIGINT at the end.

    .venv/bin/python bench/fuzz_graph.py                          # 20,000 messages at 300/s, about 1.5 minutes
    .venv/bin/python bench/fuzz_graph.py --messages 50000 --rate 500 --seed 7

Writes results/bench/fuzz_graph.json (--out). Exit code 1 when a node crashed, grew by more than --max-growth-mb,
or the episode afterwards did not complete.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=20000)
    parser.add_argument("--rate", type=float, default=300.0, help="messages per second")
    parser.add_argument("--seed", type=int, default=35)
    parser.add_argument("--max-growth-mb", type=float, default=100.0, help="peak RSS over the RSS before, per node")
    parser.add_argument("--out", default=str(ROOT / "results" / "bench" / "fuzz_graph.json"))
    args = parser.parse_args()

    from gvpwm_ros.ros import convert
    from gvpwm_ros.ros.environment import free_domain_id, ros_environment
    from gvpwm_ros.ros.fuzz import NODE_NAMES, Fuzz
    from gvpwm_ros.ros.harness import HORIZON, Participant, graph_params, make_assets, start_node, stop_node

    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fuzz_graph_") as tmp:
        work = Path(tmp)
        env = ros_environment(free_domain_id(), base=dict(os.environ, ROS_LOG_DIR=str(work / "ros_logs")))
        assets = make_assets(work / "assets", HORIZON)
        params = graph_params(assets, HORIZON, sim_node={"episodes": 0, "auto_reset": False, "republish_s": 0.5})
        processes = {n: start_node(n, params[n], env, work / f"{n}.log") for n in NODE_NAMES}
        participant = Participant(env)
        episode, stop_codes = {"completed": False}, {}
        try:
            fuzz = Fuzz(participant, processes, args.seed, HORIZON)
            fuzz.start()
            print(f"graph up (domain {env['ROS_DOMAIN_ID']}); sending {args.messages} messages at {args.rate:g}/s",
                  flush=True)
            marks = iter(range(5000, args.messages, 5000))
            mark = [next(marks, None)]

            def progress(n: int) -> None:
                if mark[0] is not None and n >= mark[0]:
                    print(f"  {n} sent, {time.monotonic() - t_start:.0f} s", flush=True)
                    mark[0] = next(marks, None)

            r = fuzz.send(args.messages, args.rate, progress=progress)
            fuzz.collect(work / "video_node.log")
            try:
                executed, final = fuzz.normal_episode()
                episode = {"completed": [m.step_index for m in executed] == list(range(HORIZON)),
                           "steps": len(executed), "done": bool(final.done), "success": bool(final.success),
                           "actions_nonzero": bool(any(abs(a) > 0 for m in executed for a in convert.msg_to_action(m)
                                                       .ravel()))}
            except (AssertionError, TimeoutError) as exc:
                episode = {"completed": False, "error": str(exc)}
        finally:
            for name, process in processes.items():
                try:
                    stop_codes[name] = stop_node(process)
                except TimeoutError:
                    stop_codes[name] = "killed after SIGINT timeout"
            participant.close()
        logs = {n: (work / f"{n}.log").read_text()[-2000:] for n in NODE_NAMES}

    rejecters = {"planner_node": ("planner", "task"), "sim_node": ("sim", "stale"), "video_node": ("task",)}
    counted = {"planner_node": r.rejected["planner"], "sim_node": r.rejected["sim"] + r.rejected["sim_stale"],
               "video_node": r.rejected["video"]}
    nodes = {}
    for name in NODE_NAMES:
        nodes[name] = {
            "must_reject": sum(r.expected[k] for k in rejecters[name]), "rejected": counted[name],
            "crashed": name in r.exit_codes, "exit_code_during_fuzz": r.exit_codes.get(name),
            "rss_before_mb": round(r.rss_before_mb.get(name, float("nan")), 1),
            "rss_peak_mb": round(r.rss_peak_mb[name], 1) if name in r.rss_peak_mb else None,
            "growth_mb": round(r.growth_mb[name], 1) if name in r.growth_mb else None,
            "exit_code_on_sigint": stop_codes.get(name)}
    nodes["sim_node"]["rejected_detail"] = {"malformed": r.rejected["sim"], "stale": r.rejected["sim_stale"]}
    result = {
        "what": "fuzz of the node graph (bench/fuzz_graph.py): hostile messages on every input topic, then a "
                "normal lockstep episode",
        "seed": args.seed, "rate_hz": args.rate, "messages_sent": sum(r.sent.values()), "sent": dict(r.sent),
        "fuzz_s": round(r.seconds, 1), "total_s": round(time.monotonic() - t_start, 1),
        "expected_rejecter": {str(k): v for k, v in r.expected.items()}, "nodes": nodes,
        "episode_after": episode,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_average": os.getloadavg()},
    }
    if any(v["crashed"] for v in nodes.values()):
        result["logs_tail"] = logs
    print(f"sent {result['messages_sent']} messages in {r.seconds:.1f} s: "
          + ", ".join(f"{k} {v}" for k, v in sorted(r.sent.items())))
    print(f"{'node':<13} {'must reject':>11} {'rejected':>9} {'crashed':>8} {'RSS before':>11} {'peak':>8} "
          f"{'growth':>7} {'exit':>5}")
    for name, n in nodes.items():
        peak = "-" if n["rss_peak_mb"] is None else f"{n['rss_peak_mb']:.1f}"
        growth = "-" if n["growth_mb"] is None else f"{n['growth_mb']:+.1f}"
        print(f"{name:<13} {n['must_reject']:>11} {n['rejected']:>9} {str(n['crashed']).lower():>8} "
              f"{n['rss_before_mb']:>8.1f} MB {peak:>5} MB {growth:>4} MB {n['exit_code_on_sigint']!s:>5}")
    print(f"episode afterwards: {episode}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    bad = (any(n["crashed"] or (n["growth_mb"] or 0) > args.max_growth_mb for n in nodes.values())
           or not episode.get("completed"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
