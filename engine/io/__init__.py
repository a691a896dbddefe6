"""Writing the engine's outputs: whole or not at all (:mod:`.atomic`)."""
