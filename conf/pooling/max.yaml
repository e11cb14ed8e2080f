# Global max pooling of the last feature map.
kind: max
