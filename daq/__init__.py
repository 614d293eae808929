"""Data acquisition: channels, sessions on disk and (later) device protocols and shared-memory rings.

Imports no other package of the project.
"""
