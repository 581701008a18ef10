"""Robot recordings replayed offline into success tables (DESIGN 8): :mod:`.stage`."""
