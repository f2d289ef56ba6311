"""Experiments built on :func:`wipmpc.run.run_scenario`.

The report, the horizon and push studies, randomized campaigns and the step-time benchmark.
"""
