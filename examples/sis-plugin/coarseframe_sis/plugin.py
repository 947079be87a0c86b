"""Entry point of the SIS plugin: contributes one timestepper named "sis"."""

import coarseframe
from coarseframe_sis.model import SIS


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"sis": SIS}
