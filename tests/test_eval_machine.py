"""The machine-speed stamp of eval records: the steal share from /proc/stat lines, and the timed product."""

import torch

from gvpwm_ros.eval.machine import cpu_jiffies, measure_speed, steal_share


def test_steal_share_from_two_proc_stat_readings(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 20 300 5 0 1 40 0 0\ncpu0 50 0 10 150 2 0 0 20 0 0\n")
    before = cpu_jiffies(stat)
    assert before == (466, 40)
    stat.write_text("cpu  160 0 30 330 5 0 1 100 0 0\n")
    # 60 + 10 + 30 + 60 = 160 jiffies passed, 60 of them stolen.
    assert steal_share(before, cpu_jiffies(stat)) == 0.375
    assert cpu_jiffies(tmp_path / "missing") is None and steal_share(None, before) is None
    stat.write_text("intr 1 2 3\n")
    assert cpu_jiffies(stat) is None


def test_measure_speed_reports_a_positive_rate_on_the_current_threads():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        speed = measure_speed(seconds=0.05)
    finally:
        torch.set_num_threads(threads)
    assert speed["gflops"] > 0 and speed["threads"] == 1
    assert speed["steal"] is None or 0.0 <= speed["steal"] <= 1.0
