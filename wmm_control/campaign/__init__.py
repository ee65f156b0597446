"""Campaigns of headless runs: `wmm sweep` (ranges of parameters) and `wmm tune` (an Optuna study), on local
processes or a Ray cluster. ROS-free."""
