"""PyBullet simulation of robot-held drilling: the world (arm + jaw phantom at 1 kHz), the
patient's jaw motion and the dental-chair layout.  Ground truth lives here; the controller
only sees it through :class:`robot.backend.RobotBackend` and an axis source."""
