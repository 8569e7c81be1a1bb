"""Applications on top of the library: the replay demo, scene building and pictures, the engine demo.

Imports any lower layer; only `learned.cli` imports these.
"""
