# make demo: one Push-T task (the first of the shipped T=25 set) with the oracle video plan, GVP-WM with the
# paper's settings on the shipped checkpoint (gvpwm_ros/checkpoints/pusht_wm.pt) except the video alignment: MSE
# instead of cosine, which is what works on our keypoint latent (first 20 T=25 tasks, results/eval/REPORT.md).
# Lockstep; the graph stops when the episode ends.   gvpwm launch pusht_demo --record bags/demo && gvpwm analyze bags/demo
nodes:
  sim_node:
    env: pusht
    mode: lockstep
    horizon: 25
    task_index: 0
    episodes: 1
    exit_when_done: true
  video_node:
    source: oracle
  planner_node:
    method: gvpwm
    planner_overrides: '{"alignment": "mse"}'
