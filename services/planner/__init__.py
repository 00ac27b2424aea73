"""The local planner (Lateral BIT*): global path + occupancy grid -> ``planner/local_path``."""
