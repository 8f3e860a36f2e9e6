"""LeRobot policy plugin of mimicd: one agent of a mimicd multi-agent policy as a LeRobot
``PreTrainedPolicy`` (type ``mimicd``).

LeRobot imports this module when it discovers installed plugins
(``lerobot.utils.import_utils.register_third_party_plugins``); importing it registers
:class:`MimicdConfig`, and LeRobot finds :class:`MimicdPolicy` in ``modeling_mimicd``.
"""

from lerobot_policy_mimicd.configuration_mimicd import MimicdConfig

__all__ = ["MimicdConfig", "MimicdPolicy", "export_agent"]


def __getattr__(name: str):
    # the model and the export import torch's and mimicd's modules: only when asked for
    if name == "MimicdPolicy":
        from lerobot_policy_mimicd.modeling_mimicd import MimicdPolicy

        return MimicdPolicy
    if name == "export_agent":
        from lerobot_policy_mimicd.export import export_agent

        return export_agent
    raise AttributeError(name)
