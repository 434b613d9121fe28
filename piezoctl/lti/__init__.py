"""LTI mathematics: systems with an exact delay, families over a parameter box, nu-gap and
stability margins, batched loop simulation with the delay exact, closed-loop modes, sampled-data
loops and controller discretization. No file, spec or stage logic here."""
