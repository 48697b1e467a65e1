"""Impact analytics (sec. 4.7, 5, 6 of the paper): one POT engine (``pot``), the
statistics of Tables 4-6 and beyond (``stats``), the per-job record (``store``), the live
service (``service``), the offline ``slosh pot`` (``offline``) and ``slosh report``."""
