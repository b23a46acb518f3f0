"""rfstudy: echo-conditioned DDPM multi-target tracking in RF sensing, a reproducible study
(arXiv 2510.25464).

Maths lives here; the story lives in ``notebooks/``. See README.md for the layers. Importing the
package has no side effects; :func:`rfstudy.core.runtime.limit_threads` sets the thread limits.
"""
__version__ = "0.1.0"
