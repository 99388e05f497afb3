"""The physics core (pure numpy/scipy/numba): rover and soil tables, wheel-soil contact (Eqs. 1-9), vehicle dynamics (Eqs. 5, 10-11), steering, quasi-static and stiff integration."""
