"""Calibration of the material parameters against observed surface flows and torques."""

__all__: list[str] = []
