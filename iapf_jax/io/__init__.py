"""Input and output: configs, atomic files, result tables and the resumable sweep store.

Imports the numerical core, never the command line.
"""
