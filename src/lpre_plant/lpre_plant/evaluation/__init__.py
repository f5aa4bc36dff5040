"""Scoring a run (no rclpy): the KPIs of the seed paper, the one scoring path for
recordings and in-process runs, the report and its plots."""
