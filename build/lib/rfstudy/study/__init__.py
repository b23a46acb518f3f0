"""Layer 5, the study: Algorithm 1's block loop (:mod:`~rfstudy.study.loop`), one checkpointable
closed-loop run (:mod:`~rfstudy.study.closed_loop`), the run cache (:mod:`~rfstudy.study.store`),
where runs execute (:mod:`~rfstudy.study.executor`), the study of many runs
(:mod:`~rfstudy.study.runner`), the notebooks' analyses (:mod:`~rfstudy.study.studies`,
:mod:`~rfstudy.study.diagnostics`, :mod:`~rfstudy.study.sweep`) and the ordered notebook list
(:mod:`~rfstudy.study.notebooks`). Imports every layer below, never plots or the CLI."""
