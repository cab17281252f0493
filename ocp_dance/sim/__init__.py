"""MuJoCo execution of Motions: the model (:mod:`.model`) and open-loop tracking (:mod:`.run`); the `simulate` command and the stabilizer are not there yet."""
