# Push-T T=25 in real time: physics at the env's 10 Hz control rate whatever the planner does; the latest command
# is held, commands more than stale_steps model steps old are dropped. GVP-WM with the tuned preset (which
# compiles its gradient), oracle plan. prepare builds and compiles the planner before
# planner_node subscribes to observations, so the episode starts after the compile (6-40 s). Its solve fits the
# 0.5 s model step on these 2 cores: p50 0.23 s, p95 0.30 s (results/bench/ros_latency.md); eager (planner_overrides
# {"compile": false}) p50 0.40 s, p95 0.52 s on the same host; the paper's settings take ~4 s a solve.
nodes:
  sim_node:
    env: pusht
    mode: realtime
    horizon: 25
    real_time_factor: 1.0
    stale_steps: 1
    episodes: 1
    exit_when_done: true
  video_node:
    source: oracle
  planner_node:
    method: gvpwm
    preset: tuned
    prepare: pusht:25
