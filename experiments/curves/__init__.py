"""Curves over seeds: the runs of a folder by variant, their statistics, their drawings and tables, and the
presets' results that ``reproduce`` writes."""
