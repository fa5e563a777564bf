"""rowbayes."""
