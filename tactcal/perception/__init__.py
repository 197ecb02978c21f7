"""Perception: what the estimators see of a tick, live and offline alike.

``observation``    the one path from a taxel image and a flange pose to a paired contact sample
``tactile``        taxel image -> contact features (paper Eq. 1); the reading's polarity
``pairing``        each tactile frame with the flange pose of its sample time
``taxel_health``   dead and hot taxels (which word carries which taxel: ``tactcal.taxel_maps``)
``line_features``  an edge's contact line (track-edge)
"""
