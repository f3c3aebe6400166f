"""The maths that training and sampling share, in one home: the flow path
(interpolation and target velocity), the cosine diffusion schedule, the Karras
consistency schedule and a smooth basis over the horizon. Pure functions of
tensors; nothing here knows a network or a sampler loop (STYLE.md,
facebookresearch/flow_matching)."""
