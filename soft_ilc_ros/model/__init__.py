"""Physical models of the actuators (pure, no ROS)."""
from soft_ilc_ros.model.spring import (ElasticTransmission, LinearSpring, QbmoveSpring, make_spring,
                                       spring_from_dict)

__all__ = ['ElasticTransmission', 'QbmoveSpring', 'LinearSpring', 'make_spring', 'spring_from_dict']
