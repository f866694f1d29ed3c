"""What is done with models and certificates: closed-loop Monte Carlo, witnesses (the lower side
of the bracket), controller synthesis and refinement, and the check of the paper's printed
constants.

May import every layer below (certificates included); never orchestration or interfaces.
"""
