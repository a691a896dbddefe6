"""Many takes at once: ``python -m engine takes``, the batch file, chunks and their seams, Dask.

A batch is many takes (mask sequences); a long take is tracked in overlapping chunks of frames,
each chunk one :class:`engine.tracking.sequence.SequenceJob` run that starts with the global
search, so chunks need nothing from each other and run anywhere. :mod:`.plan` reads the batch file
and cuts the chunks, :mod:`.chunk` runs one (on a worker), :mod:`.seams` joins a take's chunks so
that the seams do not jump, :mod:`.outputs` writes each take's folder atomically, :mod:`.cluster`
is the only module that imports Dask (lazily: the engine and the Blender extension never need
it), :mod:`.run` drives a batch. Units are the engine's (mm, degrees).
"""
