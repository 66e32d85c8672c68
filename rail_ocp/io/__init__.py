"""Files: atomic writes of CSV, JSON and any other file (the bottom of the package, no model)."""
