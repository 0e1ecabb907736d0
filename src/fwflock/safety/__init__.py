"""Runtime assurance and imperfect links: the separation shield and the communication model."""
