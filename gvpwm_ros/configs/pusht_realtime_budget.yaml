# Push-T T=25 in real time: physics at the env's 10 Hz control rate whatever the planner does; the latest command
# is held, commands more than stale_steps model steps old are dropped. GVP-WM with a solve budget that fits the
# 0.5 s model step on 2 cores (the paper's settings take ~4 s a solve here: pusht_realtime.yaml), oracle plan.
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
    planner_overrides: '{"I_alm": 5, "O_alm": 4, "C": 64}'
