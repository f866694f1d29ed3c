"""The edge: the command line, model files, certificate files, the reports and the figures.

Translates strings into enums and options and results into text; may import every layer.
"""
