"""Playing and drawing episodes: the env a recording plays in (in this process or a child), its frames and
captions, the film strip of a run's recordings, and the watcher that records episodes while a run trains."""
