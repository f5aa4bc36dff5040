"""The engine model (no rclpy): components, thermodynamics, valves, servos, parameters and
calibration, the NLSS models f_c and f_s, limits, the start sequence, the plant and its trim."""
