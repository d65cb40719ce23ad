"""Robots without a shared frame: relative poses of their maps and a pose graph of frames.

:mod:`~robot_agent.frames.registration` estimates the transform between two robots' occupancy
maps with no initial guess and refuses what it cannot tell apart;
:mod:`~robot_agent.frames.graph` keeps the accepted transforms between robot frames, refines or
rejects later estimates, and chains them through teammates. Pure code, no I/O.
"""
