"""MultipleCupSuctionNet: surface masks from a YOLO-style network, surface normals from depth, the
network's feature maps warped into each surface's own view (eq. 3, `grid_sample`), rotated grasp boxes
predicted there, cups activated on the predicted mask."""
