"""Dataset layouts that ``vtr convert`` reads."""
