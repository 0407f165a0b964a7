"""Result objects, servo export, reports, figures and result folders."""
