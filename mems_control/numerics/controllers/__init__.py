"""Controllers (no rclpy): nonlinear H-infinity (6.96–6.112) and adaptive neurofuzzy.

Besides the two laws: the Takagi–Sugeno approximator they share and the command guard.
"""
