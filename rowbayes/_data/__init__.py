"""The sample data and model configs shipped inside the package: ``samples/`` (the
repository's ``data/``, written by ``data/make_samples.py``) and ``models/`` (the repository's
``models/``); both top-level folders are links to these."""
