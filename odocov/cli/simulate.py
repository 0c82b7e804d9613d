"""``odocov simulate`` (placeholder until the simulator lands)."""

import click


@click.command()
def simulate() -> None:
    """Generate runs with known truth."""
    raise click.UsageError("not yet")
