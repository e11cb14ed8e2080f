"""imitcli: lightweight direct-policy imitation learning for robot navigation."""

__version__ = "0.1.0"
