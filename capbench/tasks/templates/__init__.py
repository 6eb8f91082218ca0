"""The 14 templates of CaP's Table VI, one file each: sampler, goal, checker and the
oracle's program (docs/tasks.md)."""
