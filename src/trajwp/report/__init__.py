"""The HTML report of a reproduction or a demo."""
