"""Assets: the asset store (DESIGN 7), procedural generators, validation and ingestion.

- :mod:`assemlm.assets.store`: ``data/assets/<source>/<object_id>/`` read/write.
- :mod:`assemlm.assets.procedural`: seeded parametric generators (``GENERATORS``).
- :mod:`assemlm.assets.validate`: geometry checks, safe repairs, contact connectivity.
- :mod:`assemlm.assets.ingest`: every source -> canonical frame -> validated store + report.

Kept free of imports so that ``assemlm.config`` can import the procedural registry lazily.
"""
