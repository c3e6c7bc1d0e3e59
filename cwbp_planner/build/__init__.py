"""Building datasets (``cwbp-planner build-dataset | validate | info | merge``).

* `jobs`: job specs (pure values whose hash gives the job id and seed), their enumeration
  from the registry, and the planner plug-in contract (``run_job`` / ``describe_planner``);
* `executors`: serial, process-pool and Ray executors with one contract;
* `driver`: runs the specs, journals each finished plan crash-safely, merges atomically;
* `tools`: ``validate`` (schema, checksum, physics recomputed) and ``info``.

The planner itself plugs in from `cwbp_planner.pipeline`; nothing here knows the stages.
"""
