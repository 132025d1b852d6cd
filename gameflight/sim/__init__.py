"""The software-in-the-loop plant: eq. (1) integrated with RK4, disturbances, closed-loop flights."""
