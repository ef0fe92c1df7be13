"""policy: TD3 and the navigation tasks; importing it registers the Gymnasium envs
``navstack/AerialNav-v0`` and ``navstack/TerrestrialNav-v0`` (see :mod:`policy.envs`)."""

import gymnasium

for _name, _cls in (("AerialNav", "AerialNavEnv"), ("TerrestrialNav", "TerrestrialNavEnv")):
    if f"navstack/{_name}-v0" not in gymnasium.registry:
        gymnasium.register(id=f"navstack/{_name}-v0", entry_point=f"policy.envs:{_cls}")
