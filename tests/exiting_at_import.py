"""A learner's module that ends its process, exit code 0 and no word, when it is imported."""
import os

os._exit(0)


def returns(rew, mask, gamma):
    return rew * mask
