"""The main job (``make run``): the project's whole story on one confined-space sequence,
from the registry through the planner and the dataset to the environment.

It sits above `cwbp_gym` and `cwbp_planner` because it uses both; ``python -m cwbp_main
--out out/main`` runs `cwbp_main.job.main`.
"""
