"""chaos_patrol: secure chaotic patrol paths and a type-3 fuzzy fractional predictive tracker.

Pure algorithm modules (no ROS) live at the top level and in ``control/``, ``link/`` and
``evaluation/``; the rclpy adapters live in ``nodes/``.
"""

__version__ = '0.1.0'
