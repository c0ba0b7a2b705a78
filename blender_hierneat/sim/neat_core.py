"""NEAT core for the module hierarchy: one import point for the neat_* files.

- neat_genome:    NeatSettings, make_neat_config, genome/reproduction classes
- neat_json:      genome <-> JSON dicts with validation, strict JSON helpers
- neat_evolution: Evolution (one population per module, exact JSON resume)
- neat_net:       compile_networks -> BatchedNet (batched, bitwise-reproducible)
"""
from .neat_genome import *  # noqa: F401,F403
from .neat_genome import __all__ as _genome_all
from .neat_json import *  # noqa: F401,F403
from .neat_json import __all__ as _json_all
from .neat_evolution import *  # noqa: F401,F403
from .neat_net import *  # noqa: F401,F403
from .neat_net import __all__ as _net_all
from .neat_evolution import __all__ as _evolution_all

__all__ = list(_genome_all) + list(_json_all) + list(_evolution_all) + list(_net_all)
