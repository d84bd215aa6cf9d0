"""The recorder's throughput: does it keep every message at a given rate, and does it count what it lost?

For each case, the recorder runs as its own process (python -m gvpwm_ros.ros.record, as gvpwm record and
launch.record start it) and this process publishes, with the graph's QoS, small action commands
(gvpwm_msgs/ActionCommand, 5 x 2 actions, about 130 bytes) and 64 x 64 rgb8 observations (sensor_msgs/Image, 12 KB)
at the given rates for a few seconds; then the recorder is stopped (SIGINT) and the bag is read back. Per topic:
sent, in the bag, missing (sent - in the bag), and the recorder's own loss count from metadata.yaml (publication
sequence number gaps). Every message carries its index (step_index, header.stamp.nanosec), so missing ones are
known exactly.

    .venv/bin/python bench/recorder_throughput.py                       # the default cases, ~1 minute
    .venv/bin/python bench/recorder_throughput.py --cases 5000:100 --seconds 5 --out /tmp/t.json

A case is SMALL:IMAGES[:DEPTH] (messages per second; DEPTH the recorder's subscription depth, default its
parameter's 1000). The defaults: the target (5,000 small + 100 images per second), twice it, the issue's 20,000 / s,
and the target with a shallow depth of 10 (losses expected: counted?). The machine's load goes into the file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASES = "5000:100,10000:200,20000:100,5000:100:10"


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, seconds (from /proc)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_case(small_rate: float, image_rate: float, depth: int | None, seconds: float, work: Path) -> dict:
    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Time

    from gvpwm_ros.ros import convert, qos
    from gvpwm_ros.ros.analyze import read_bag
    from gvpwm_ros.ros.environment import free_domain_id, ros_environment
    from gvpwm_ros.ros.losses import read_losses

    env = ros_environment(free_domain_id(), base=dict(os.environ, ROS_LOG_DIR=str(work / "ros_logs")))
    name = f"{int(small_rate)}_{int(image_rate)}" + (f"_depth{depth}" if depth else "")
    bag, log = work / f"bag_{name}", work / f"recorder_{name}.log"
    command = [sys.executable, "-m", "gvpwm_ros.ros.record", "--ros-args", "-p", f"bag:={bag}"]
    if depth:
        command += ["-p", f"depth:={depth}"]
    recorder = subprocess.Popen(command, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node(f"throughput_{os.getpid()}", context=context)
        command_msg = convert.action_to_msg(np.full((5, 2), 0.25), 0, "bench", Time())
        image_msg = convert.image_to_msg(np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8),
                                         Time())
        small = node.create_publisher(type(command_msg), "action", qos.COMMAND)
        images = node.create_publisher(type(image_msg), "observation", qos.OBSERVATION)
        deadline = time.monotonic() + 60
        while small.get_subscription_count() < 1 or images.get_subscription_count() < 1:
            if recorder.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the recorder did not subscribe; see {log}")
            time.sleep(0.05)
        time.sleep(1.0)  # discovery both ways (DDS drops samples from a writer its reader does not know yet)
        cpu_before = cpu_seconds(recorder.pid)
        sent_small = sent_images = 0
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < seconds:
            while sent_small < min(elapsed, seconds) * small_rate:
                command_msg.step_index = sent_small
                small.publish(command_msg)
                sent_small += 1
            while sent_images < min(elapsed, seconds) * image_rate:
                image_msg.header.stamp = Time(sec=1, nanosec=sent_images)
                images.publish(image_msg)
                sent_images += 1
            time.sleep(0.0005)
        publish_s = time.monotonic() - t0
        time.sleep(1.0)  # the recorder's queues drain (it also drains after SIGINT)
        recorder_cpu = cpu_seconds(recorder.pid) - cpu_before
        recorder.send_signal(signal.SIGINT)
        recorder.wait(60)
        node.destroy_node()
    finally:
        context.try_shutdown()
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
    topics = read_bag(bag)
    got_small = sorted(int(m.step_index) for _, m in topics.get("action", []))
    got_images = sorted(int(m.header.stamp.nanosec) for _, m in topics.get("observation", []))
    ledger = read_losses(bag)
    counted = ledger.lost_by_topic() if ledger else {}
    exit_line = next((line for line in log.read_text().splitlines() if line.startswith("recorder: wrote")), "")
    result = {"case": name, "small_rate_hz": small_rate, "image_rate_hz": image_rate,
              "depth": depth or 1000, "seconds": round(publish_s, 2), "recorder_exit": recorder.returncode,
              "recorder_cpu_share": round(recorder_cpu / (publish_s + 1.0), 3), "exit_line": exit_line,
              "topics": {}}
    for topic, sent, got in (("action", sent_small, got_small), ("observation", sent_images, got_images)):
        missing = sent - len(set(got))
        result["topics"][topic] = {
            "sent": sent, "achieved_rate_hz": round(sent / publish_s, 1), "in_bag": len(got),
            "duplicates": len(got) - len(set(got)), "missing": missing,
            "recorder_counted_lost": counted.get(f"/{topic}"),
            "count_matches": counted.get(f"/{topic}") == missing}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=DEFAULT_CASES, help=f"SMALL:IMAGES[:DEPTH],... (default {DEFAULT_CASES})")
    parser.add_argument("--seconds", type=float, default=4.0, help="publishing time per case")
    parser.add_argument("--out", default=str(ROOT / "results" / "bench" / "recorder_throughput.json"))
    args = parser.parse_args()
    from gvpwm_ros.ros.environment import apply_to_current_process

    apply_to_current_process()
    results = []
    with tempfile.TemporaryDirectory(prefix="recorder_throughput_") as tmp:
        for case in args.cases.split(","):
            parts = [float(x) for x in case.split(":")]
            small_rate, image_rate = parts[0], parts[1]
            depth = int(parts[2]) if len(parts) > 2 else None
            r = run_case(small_rate, image_rate, depth, args.seconds, Path(tmp))
            results.append(r)
            a, o = r["topics"]["action"], r["topics"]["observation"]
            print(f"{r['case']:>20}: action {a['in_bag']}/{a['sent']} (missing {a['missing']}, counted "
                  f"{a['recorder_counted_lost']}), observation {o['in_bag']}/{o['sent']} (missing {o['missing']}, "
                  f"counted {o['recorder_counted_lost']}); recorder CPU {100 * r['recorder_cpu_share']:.0f}% of a "
                  f"core", flush=True)
    out = {"what": "recorder throughput: messages sent at fixed rates with the graph's QoS vs in the bag vs the "
                   "recorder's own loss count (bench/recorder_throughput.py)",
           "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load_average": os.getloadavg()},
           "cases": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
