//! rop-planner: the reduced-order ("pseudo 3-D") trajectory optimizer of the report, as a pure library.
