"""What PatchWAM needs to make its own demonstration data in a simulator."""
