"""The experiments: one package per paper, and the studies and teaching material beside them.

- :mod:`.oblique` -- paper 000, Liu, Rice, Shekhar 2017: EM-tracked oblique-viewing endoscopes
  (``notebooks/10_oblique_endoscope.ipynb``);
- :mod:`.board_motion` -- paper 001, 2017: endoscope-to-optical-tracker calibration, moving the board
  (AX=BYC) vs moving the endoscope (``notebooks/20_board_vs_endoscope.ipynb``);
- :mod:`.progressive` -- paper 002: progressive hand-eye calibration of a stereo laparoscope with an
  invariant dot (``notebooks/30_progressive_handeye.ipynb``);
- :mod:`.design` -- the hand-eye design study (``notebooks/40_design_study.ipynb``);
- :mod:`.guided_acquisition` -- guided against random hand-eye acquisition, simulated (``docs/guidance.md``);
  :mod:`.guided_emulator` the same session through the NDI emulator, :mod:`.guided_live` the live loop
  (:mod:`endolab.acquire.guided_hand_eye`) with a simulated user;
- :mod:`.teaching` -- the calibration concepts of ``notebooks/03_calibration_concepts.ipynb``;
- :mod:`.catalogue` -- the named studies and recorded datasets the command line finds.

Every paper package has the same modules for the same roles (``docs/architecture.md``).
"""
