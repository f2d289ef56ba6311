"""Studies: families of closed-loop runs that measure one claim of the paper."""
