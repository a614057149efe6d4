"""trenchbot's built-in plugins, one package per kind."""
