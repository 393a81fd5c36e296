"""The multi-cup vacuum planners of MultipleCupSuctionNet's paper: the geometric planner (`msc`), its two
baselines (`msc-single`, `msc-footprint`) and the network (`msc-net`, in `net`). All of them describe a
hand pose on a planar surface as (u, v, theta) in that surface's own view (`homography`) and activate
cups by their overlap with the surface (`cups`)."""
