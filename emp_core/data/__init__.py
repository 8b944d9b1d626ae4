"""Data: the demonstration value object, data set loaders, preprocessing, segmentation, synthetic demos."""
