"""Layer 1, the simulator: the uniform linear arrays and DFT codebook (:mod:`~rfstudy.sim.array`),
the echo model (:mod:`~rfstudy.sim.echo`), targets, clutter and their motion
(:mod:`~rfstudy.sim.scene`) and the link budget (:mod:`~rfstudy.sim.linkbudget`). Imports only
:mod:`rfstudy.core`; every run's cache key holds this layer's code."""
