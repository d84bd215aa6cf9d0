# gvpwm_ros: make setup | test | demo | clean. The logic lives in scripts/.
.PHONY: setup test demo clean

# Create or update .venv (quick when nothing changed: stamp files keyed to content hashes).
setup:
	bash scripts/setup.sh

test: setup
	bash scripts/test.sh

# TODO(planner): run one demo episode (sim_node + video_node + planner_node on a Push-T
# task) once the planner exists; until then the demo only shows the command line.
demo: setup
	.venv/bin/gvpwm --help
	@echo "demo: the demo episode (sim_node + video_node + planner_node) lands with the planner; not yet available."

# Back to a fresh clone: removes the venv, build/ and caches (the next setup takes about a minute).
clean:
	rm -rf .venv build .pytest_cache *.egg-info
	find gvpwm_ros tests -name __pycache__ -type d -prune -exec rm -rf {} +
