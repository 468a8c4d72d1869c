"""The contract between host and controller, imported by both sides.

Today it holds the robot description both sides read (:mod:`protocol.robot`) and the package's
error tree (:mod:`protocol.errors`).
"""
