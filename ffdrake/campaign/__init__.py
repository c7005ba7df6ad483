"""Robustness campaigns (Section VII, Fig. 6): the controller and the estimator run on randomly perturbed models of
the robot while the plant stays nominal.

Modules: `perturbation` (the uncertain models and their seeds), `records` (a member's task and record, the
campaign folder), `executors` (where members run: serial, a process pool, Dask), `runner` (the folder, resume and
progress loop), `summary` (members.csv, summary.json, envelope.png), `sweeps` (a campaign per value of a scenario
field). See docs/campaigns.md for what a campaign writes.

The controller comparison (`ffdrake compare`) is a grid of campaigns: `compare` (the cases and their runs),
`sensor_levels`, `roll_mode` (the loop-delay model of the EE roll), `compare_tables`, `compare_plots`.
"""
