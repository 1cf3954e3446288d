"""formation_core: the paper's maths, pure Python + numpy, no ROS.

Modules: :mod:`.formation` (F of eq. 1, its gradient, shapes), :mod:`.reference` (eqs. 4-7),
:mod:`.paths` (p0 and eq. 9), :mod:`.sensing` (the sensing digraph, Sec. 3), :mod:`.certificate`
(Sec. 3.1), :mod:`.plants` (tracking models), :mod:`.defaults` (every default of a plant, a law
and the sensing), :mod:`.models` (robot models, laws and sensing, and their rules),
:mod:`.validation` (the one checker of configuration; non-finite states), :mod:`.scenario`
(validated configuration), :mod:`.simulate` (the batch simulator).
"""
