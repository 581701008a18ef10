"""Training stages: the geometry warm-up (:mod:`.warmup`) and their shared checkpointing."""
