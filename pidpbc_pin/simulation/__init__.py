"""The simulation engine: the controller protocol, the closed loop and its plants."""

from .protocol import Controller, SupportsSetpoints, SupportsStop

__all__ = ["Controller", "SupportsSetpoints", "SupportsStop"]
