"""Recordings of the bench: rosbag2-style MCAP writing, reading and recovery, and the
recorder and player nodes."""
