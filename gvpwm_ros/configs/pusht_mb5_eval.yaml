# The 50 Push-T T=25 tasks one after the other with the MB-5 (motion-blurred) video plan, GVP-WM, lockstep;
# record it (--record bags/mb5) and `gvpwm analyze` gives the success rate.
nodes:
  sim_node:
    env: pusht
    mode: lockstep
    horizon: 25
    episodes: 50
    exit_when_done: true
  video_node:
    source: mb5
  planner_node:
    method: gvpwm
