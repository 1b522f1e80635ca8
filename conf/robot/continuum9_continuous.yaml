# continuum9 with continuous joints (range: null, never clipped): the paper's simulated arm,
# whose joints had no limits (the paper lists joint limits as future work). Table 4 runs on it;
# with continuum9's [-pi, pi] limits every local controller stalls on task 3 (docs/far-targets.md).
name: continuum9_continuous
convention: standard
dh:
  - {a: 0.05, alpha: pi/2, range: null}
  - {a: 0.05, alpha: pi/2, range: null}
  - {a: 0.05, alpha: -pi/2, range: null}
  - {a: 0.05, alpha: pi/2, range: null}
  - {a: 0.05, alpha: -pi/2, range: null}
  - {a: 0.05, alpha: pi/2, range: null}
  - {a: 0.05, alpha: -pi/2, range: null}
  - {a: 0.05, alpha: pi/2, range: null}
  - {a: 0.05, alpha: 0, range: null}
sites: [link9_end]
