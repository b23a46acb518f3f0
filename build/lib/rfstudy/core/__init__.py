"""Layer 0, core: what every layer shares and nothing in the study depends on. Types of a block
(:mod:`~rfstudy.core.types`), seed streams (:mod:`~rfstudy.core.seeds`), the pinned arithmetic and
thread limits (:mod:`~rfstudy.core.runtime`), environment variables (:mod:`~rfstudy.core.envvars`),
profiles and their validation (:mod:`~rfstudy.core.params`, :mod:`~rfstudy.core.checks`), atomic
writes (:mod:`~rfstudy.core.safeio`), run budgets (:mod:`~rfstudy.core.budget`) and progress
(:mod:`~rfstudy.core.progress`). Imports nothing from the layers above."""
