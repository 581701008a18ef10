"""pybullet, imported without the build-time banner its C module prints to stderr (shown at
``-v``): ``from assemlm.bullet import pb``."""

from assemlm.log import quiet_import

pb = quiet_import("pybullet")
