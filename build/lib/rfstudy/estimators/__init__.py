"""Layer 2, what is computed from one block: subspace estimators (:mod:`~rfstudy.estimators.doa`),
Cramér-Rao bounds (:mod:`~rfstudy.estimators.bounds`), beam scores and selection
(:mod:`~rfstudy.estimators.beams`), features and normalisers (:mod:`~rfstudy.estimators.features`)
and scores (:mod:`~rfstudy.estimators.metrics`). Imports only the simulator and core."""
