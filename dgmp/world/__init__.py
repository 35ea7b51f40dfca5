"""The world: the robot, the scenes and tasks, collision checking and the physics.

Chapter 1 (the robot and the tasks) walks through it.

* :mod:`~dgmp.world.robot`: the seated Nao stand-in (6 joints, URDF, forward kinematics, tools);
* :mod:`~dgmp.world.scene`: scenes (table, chair, bowl, cup, obstacles) and their JSON files;
* :mod:`~dgmp.world.tasks`: the sugar and cleaning tasks, their case sets and obstacle presets;
* :mod:`~dgmp.world.collision`: the collision checker the planners use;
* :mod:`~dgmp.world.sim`: the PyBullet world, the sugar grains and their reference physics;
* :mod:`~dgmp.world.planar`: a 2-D planning problem (Figure 4 and the planner tests).
"""
