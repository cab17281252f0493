"""MuJoCo execution of Motions (in progress: the model)."""
