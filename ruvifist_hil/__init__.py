"""ruvifist-hil: hardware-in-the-loop bridge for the RUVIFIST AUV (MDM Lab, University of Florence)."""

__version__ = "0.1.0"
