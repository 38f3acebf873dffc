//! Small dense linear algebra on column-major buffers, allocation-free (the solver's hot path).
