"""swingjax: batched MuJoCo-MJX studies of an EKF payload-swing damper for ArduPilot multirotors."""

__version__ = "0.1.0"
