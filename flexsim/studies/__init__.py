"""Studies made of many runs or of a whole scenario: refinement against exact solutions, closed-loop poles, parameter sweeps."""
