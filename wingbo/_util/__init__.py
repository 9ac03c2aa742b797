"""Small helpers with no knowledge of wings, optimisers or the CLI (files, JSON, threads, ...)."""
