"""The bench that composes the parts: the in-process closed loop, reference schedules,
operating points, campaigns and their executors, the SIL graph launcher, the comparison."""
