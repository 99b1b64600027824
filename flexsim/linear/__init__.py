"""Linear analysis of an assembled model: the one state-space form, exact discretization, statics, natural frequencies."""
