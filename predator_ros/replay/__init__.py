"""Offline replay of a bag through the loop-closure pipeline (`replay_bag`): in process (the default,
deterministic) or in real time into a running registrar node; evaluation, plots and the demo."""
