"""ffdrake: free-floating space robots with nonzero momentum, on Drake."""
