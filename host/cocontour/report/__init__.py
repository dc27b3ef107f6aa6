"""`cocontour report`: figures and summaries of plans and runs (matplotlib,
imported lazily)."""
