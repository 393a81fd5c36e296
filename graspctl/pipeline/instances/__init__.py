"""The learned class-agnostic instance segmenter (`segment --method net`): msc-net's backbone, neck and
YOLACT-style mask head trained on every object of synthetic scenes instead of their surfaces."""
