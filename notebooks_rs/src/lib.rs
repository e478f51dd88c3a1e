//! Notebooks: small programs that read campaign tables and write plots and reports. Filled in
//! by the notebooks issue.
