"""The real-robot backend of the ``bbrl`` seam: drivers, cameras, ArUco perception, calibration, safety.

``robot`` imports ``bbrl``, never the reverse; Hydra instantiates
:class:`robot.backend.RobotBackend` from ``conf/env/robot.yaml`` (see ``robot/README.md``).
"""
