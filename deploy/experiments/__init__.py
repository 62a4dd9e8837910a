"""Many runs and their tables: sweep, tune, study, the demo and ``zentrack simulate``."""
