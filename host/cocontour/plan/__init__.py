"""Planners over the model: the paper's tree search and the mono baseline
(paper), the balanced split, the time-optimal profile (topp), the fastest
traversal, the speed check before any search, and servo-lag compensation."""
