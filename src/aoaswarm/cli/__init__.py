"""Command-line interface (``aoaswarm``)."""
