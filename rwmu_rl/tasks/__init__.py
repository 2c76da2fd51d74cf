"""Tasks: observation layouts, commands, reward and termination terms, defined once for sim and imagination."""
