"""A user's module that never finishes its import (a loop at module level): for the bisect's time limit."""
while True:
    pass
