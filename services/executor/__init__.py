"""The policy executor: walks a PCCTP policy, decides stochastic edges by timer, samples."""
