"""NEAT on neat-python for the module hierarchy: one import point for its parts.

- genome:     NeatSettings, make_neat_config, genome/reproduction classes
- species:    FastSpeciesSet (neat's speciation, the same results, distances a row at a time)
- serial:     genome <-> JSON dicts with validation (strict JSON text: sim/util/jsonio.py)
- evolution:  Evolution (one population per module, exact JSON resume)
- network:    compile_networks -> BatchedNet (batched, bitwise-reproducible)
"""
from .genome import *  # noqa: F401,F403
from .genome import __all__ as _genome_all
from .species import *  # noqa: F401,F403
from .species import __all__ as _species_all
from .serial import *  # noqa: F401,F403
from .serial import __all__ as _json_all
from .evolution import *  # noqa: F401,F403
from .network import *  # noqa: F401,F403
from .network import __all__ as _net_all
from .evolution import __all__ as _evolution_all

__all__ = list(_genome_all) + list(_species_all) + list(_json_all) + list(_evolution_all) + list(_net_all)
