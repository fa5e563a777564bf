"""Protocol design (placeholder on the branch: being written)."""


def protocol_study(spec, table, folder, *, progress=True, **options):
    raise NotImplementedError
