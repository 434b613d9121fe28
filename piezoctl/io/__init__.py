"""Input and output: the spec (YAML, pydantic, the one validation pass), measurement files,
the pipeline of stages and its artifacts, the output folder policy and lock, atomic writes,
plots, and the error boundary of the command line (exit codes, signals, warnings)."""
