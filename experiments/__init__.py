"""Runnable entry points (``python -m experiments.<name>``) and the named experiment presets."""
