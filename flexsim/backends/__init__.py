"""Other simulators that run flexsim's models: exudyn."""
