"""Linear analysis of an assembled model: state space, statics, natural frequencies, closed-loop poles."""
