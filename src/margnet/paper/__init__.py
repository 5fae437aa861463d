"""The paper's reproduction: experiments, sweeps, report, figures, Fig. 7, filter tuning."""
