"""Vectorised quaternion, dual quaternion and transform math."""
