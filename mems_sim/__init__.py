"""Device models of the MEMS and the plant simulator (chapter sections 6.2 and 6.3)."""
