"""Evaluation: run planners on the fixed task sets in the simulators and score the final states."""
