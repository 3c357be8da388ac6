"""metawalker: learning to control the Meta passive dynamic walker.

A faithful MuJoCo model of the 2D walker "Meta" (Schuitema, Hobbelen, Jonker,
Wisse, Karssen, TU Delft 2005), its own PD hip controller, and the paper's
learning controller: Watkins' Q(lambda) on CMAC tile coding.
"""

__version__ = "0.7.0"


def _register() -> None:
    """Register the Gymnasium environments; without Gymnasium (e.g. on the robot) there are none."""
    try:
        from metawalker.envs import register_envs
    except ModuleNotFoundError as exc:
        if exc.name != "gymnasium":
            raise
        return
    register_envs()


_register()
