"""The model against a measurement: residual statistics, modal identification, compare, diagnose."""
