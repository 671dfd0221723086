"""Layer 3: the paper's learners. Algorithm 1 (qlambda.py), Algorithm 2 (qlbgfc.py), GA operators,
co-evolution and the reward-based GA."""
