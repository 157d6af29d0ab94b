"""Arm dynamics read from model files (URDF by Pinocchio), behind `smcd.control.dynamics`.

Outside `smcd.control` because it reads files and imports an optional extra.
"""
