//! Software rendering of strands over a bust.
