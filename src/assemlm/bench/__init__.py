"""AssemBench generation: assembly order, steps, labels, shards, splits."""
