# gvpwm_ros: make setup | test | demo | clean. The logic lives in scripts/.
.PHONY: setup test demo clean

# Create or update .venv (quick when nothing changed: stamp files keyed to content hashes).
setup:
	bash scripts/setup.sh

test: setup
	bash scripts/test.sh

# One Push-T task (first of the T=25 set), oracle video plan, GVP-WM on the shipped checkpoint, through the ROS graph
# (gvpwm_ros/configs/pusht_demo.yaml): prints success and planning time; bag bags/demo, video results/demo/*.mp4.
demo: setup
	rm -rf bags/demo results/demo
	.venv/bin/gvpwm launch pusht_demo --record bags/demo
	.venv/bin/gvpwm analyze bags/demo --out results/demo

# Back to a fresh clone: removes the venv, build/ and caches (the next setup takes about a minute).
clean:
	rm -rf .venv build .pytest_cache *.egg-info
	find gvpwm_ros tests -name __pycache__ -type d -prune -exec rm -rf {} +
