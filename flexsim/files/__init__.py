"""Files: TOML model and scenario files, result archives, measurement files, the comparison history. The only package that opens files."""
