"""The simulated twin of the paper's four real tasks (DESIGN 8, 9, 12): the Rizon 4s, the tasks,
trials, their recordings and the ``twin`` stage."""
