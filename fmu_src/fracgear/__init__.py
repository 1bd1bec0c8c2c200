"""fracgear: two-stage gear train with fractional Kelvin-Voigt tooth coupling."""
__version__ = "0.1.0"
