"""Studies made of many runs: refinement against exact solutions, parameter sweeps."""
