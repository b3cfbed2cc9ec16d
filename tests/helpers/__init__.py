"""What several test modules share and pytest does not collect: no ``test_`` names here.

``fvfe`` (the FiPy / scikit-fem columns and their checks), ``figures`` (which texts of a drawn
figure overlap), ``limits`` (the hang bound), ``outputs`` (comparing two runs' files),
``scenes`` (the tiny scene texts, and setting keys in one). Imported as ``helpers.<module>``:
``tests/`` is on ``sys.path`` under pytest's default (rootdir, prepend) import mode; the
shared fixtures live in ``tests/conftest.py``."""
