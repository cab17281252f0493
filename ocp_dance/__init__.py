"""ocp-dance: make a biped humanoid robot dance what a human danced.

Pipeline: capture -> leg-task recognition (Nakaoka et al. 2007, §4) -> robot motion
(paper baseline or whole-body optimal control) -> evaluation and MuJoCo execution.
"""

__version__ = "0.1.0"
