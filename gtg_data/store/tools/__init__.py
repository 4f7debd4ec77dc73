"""Whole-store tools behind the CLI verbs, built on store.engine and store.format: verify (`gtg-data
verify`), repair (`gtg-data repair`), migrate (`gtg-data migrate`) and summary (`gtg-data info`)."""
