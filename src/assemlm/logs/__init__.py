"""Robot recordings in the log schema of DESIGN 8 (the writer; the twin records its trials with it)."""
