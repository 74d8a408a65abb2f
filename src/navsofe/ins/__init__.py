"""Aided inertial navigation over recorded data: IMU error models and Allan variance, the INS
error-state model, coarse alignment, lever arms, loosely and tightly coupled GNSS aiding,
vehicle motion constraints, and the closed-loop filter / RTS smoother on navsofe's engine.

See ``docs/real-data.md`` for the processing configuration and the results on real data.
"""
