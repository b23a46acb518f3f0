"""rfstudy: echo-conditioned DDPM multi-target tracking in RF sensing, a reproducible study.

Maths lives here; the story lives in ``notebooks/``. See README.md.
"""
__version__ = "0.1.0"
