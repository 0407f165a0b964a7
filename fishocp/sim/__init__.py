"""Direct dynamics (Fig. 3), steady-state analysis, the closed-form inverse (23)-(29)."""
