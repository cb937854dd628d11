"""bloomtrack: find and follow the front of an algal bloom with an AUV (Fonseca et al.)."""

__version__ = "0.1.0"
