# Push-T T=25 in real time: physics at the env's 10 Hz control rate whatever the planner does; the latest command
# is held, commands more than stale_steps model steps old are dropped. GVP-WM with the tuned preset and 100
# refinement candidates instead of 500, for slower machines: solve p50 0.35 s, p95 0.42 s on these 2 cores with the
# eager gradient (2026-12-14); 16/20 of the first 20 validation T=25 tasks in lockstep, against 18/20 with 500.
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
    planner_overrides: '{"C": 100}'
