"""The command-line plumbing every command shares: arguments and values, the one-line failures and exit
codes, signals and stops, the table of tools and their console scripts."""
